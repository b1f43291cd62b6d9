# SPDX-License-Identifier: GPL-3.0-or-later
"""`python -m solver`: see solver/cli.py."""
import sys

from .cli import main

sys.exit(main())
