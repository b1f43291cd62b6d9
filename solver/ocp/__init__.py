# SPDX-License-Identifier: GPL-3.0-or-later
"""The optimal-control problem of the prediction (paper §6), transcribed for IPOPT: per-sample kernels
(kernels.py), the NLP and its solver (nlp.py), the start guess (guess.py) and the check of a motion against every
constraint (motion.py). solver/predictor.py drives them."""
