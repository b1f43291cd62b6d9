# SPDX-License-Identifier: GPL-3.0-or-later
"""Per-sample CasADi SX kernels of the prediction: the constraint rows of one output sample, their Jacobian and
Hessian, the effort objective, and the hand-target distance, as functions of one sample's variables
w = [q, qd, qdd, y] (rad, rad/s, rad/s^2; y the split variables of the metabolic objective, ocp/nlp.py) and of
the body: the model's numbers (params.values), an input like the loads. The Hessian kernel gives its block in the
sample's own decision variables (its control points and split variables), so that the NLP only adds blocks.

Built once per layout (every body of the family shares them), load structure and objective, and shared by the
coarse and full grids. The derivative kernels are built only when used: where their compiled C is in the disk
cache (compiled.py), the NLP loads that instead and never differentiates here.
"""
from __future__ import annotations

from collections.abc import Callable
from functools import cached_property

import casadi as ca

from ..cache import cached
from ..dynamics import LOAD_PARAMS, inverse_dynamics_sx
from ..kinematics import frames_sx
from ..model import Model
from ..params import layout, symbolic
from . import batched, compiled

__all__ = ["SampleKernels", "sample_kernels", "on_own_variables", "COMPILED", "PER_SAMPLE", "SUPPORT",
           "TARGET_PARAMS"]

# the kernels worth compiling: those of the constraints, their Jacobian and the Hessian. A compiled kernel carries
# no derivatives, and the NLP gives IPOPT every derivative itself, so CasADi differentiates none of them (the effort
# objective's node_obj, inside f, stays in the VM)
COMPILED = ("node_val", "node_jac", "node_hess", "hand_jac", "hand_hess")
# which of each compiled kernel's inputs differ from sample to sample (the loads and the body are shared)
PER_SAMPLE = {"node_val": (True, False, False), "node_jac": (True, False, False),
              "node_hess": (True, False, True, True, True, False), "hand_jac": (True, True, False),
              "hand_hess": (True, True, True, False)}
SUPPORT = 4             # control points of a cubic B-spline that carry one sample (ocp/nlp.py, node_hess)
TARGET_PARAMS = 8       # a hand target's parameters: centre (3), 1 / tolerance^2, direction (3), half length


def on_own_variables(dw: ca.SX | ca.MX | ca.DM, hessian: ca.SX | ca.MX) -> ca.SX | ca.MX:
    """The upper triangle of dw^T hessian dw, in this order of products: a Hessian in w taken onto the variables
    that w is linear in (dw = dw/dz). node_hess takes it in SX inside the kernel, NLP._on_samples the same in MX
    over all samples (block-diagonal), so that both give the same numbers to the bit."""
    return ca.triu(ca.mtimes(ca.mtimes(dw.T, hessian), dw))


def sample_kernels(model: Model, structure: tuple[tuple[int, str], ...], objective: str) -> SampleKernels:
    """The kernels for `model`'s layout, loads of `structure` ((link, frame) per load) and `objective`."""
    return cached(layout(model).key, ("kernels", structure, objective),
                  lambda: SampleKernels(model, structure, objective))


class SampleKernels:
    """node_val (w, loads, body) -> c; node_jac -> (c, dc/dw); node_hess (w, loads, mu, sw, basis, body) -> the
    upper triangle of the Hessian of mu.c + sw e in the sample's own decision variables [P, y]: P its SUPPORT
    control points of every joint (joint-major: joint j's control point i at j * SUPPORT + i, rad), y its split
    variables; basis (3, SUPPORT) gives q, qd, qdd from P (rows: the spline's basis and its first two derivatives
    at the sample, 1, 1/s, 1/s^2). node_obj -> (e, de/dw) the effort; tau (w, loads, body) -> joint torques;
    hand_jac (q, target, body) -> (d, dd/dq), d the squared grip-target distance over the squared tolerance, target
    = (centre (3, m, root frame), 1 / tolerance^2, direction (3), half length (m)): the distance to a segment (a
    free-pace path's), the centre's point for a zero direction and length; C1 at the segment's ends;
    hand_hess (q, target, lam, body) -> lam d2d/dq2, in q (the NLP takes it onto the control points: inside the
    kernel that was hardly faster for a path's many targets, docs/performance.md). over(name, ...) maps a kernel
    of COMPILED as loaded compiled C where the disk cache has it, else the VM's."""

    def __init__(self, model: Model, structure: tuple[tuple[int, str], ...], objective: str) -> None:
        view, body = symbolic(model)
        n, nl = model.n_dof, len(structure)
        metab = objective == "metabolic"
        ny = 4 * n if metab else 0
        self.m = 2 * n if metab else n
        w = ca.SX.sym("w", 3 * n + ny)
        q, qd, qdd, y = w[:n], w[n:2 * n], w[2 * n:3 * n], w[3 * n:]
        loads = ca.SX.sym("loads", LOAD_PARAMS, nl)
        tau = inverse_dynamics_sx(view, q, qd, qdd, structure, loads, 1.0)
        if metab:
            t_pos, t_neg, p_pos, p_neg = y[:n], y[n:2 * n], y[2 * n:3 * n], y[3 * n:]
            c = ca.vertcat(tau - (t_pos - t_neg), (t_pos - t_neg) * qd - (p_pos - p_neg))
            effort = ca.SX(0)
        else:
            c = tau
            tmax = ca.if_else(tau >= 0, view.torque_pos, view.torque_neg)
            effort = ca.sumsqr(tau / tmax)
        q_hand, target = ca.SX.sym("q", n), ca.SX.sym("target", TARGET_PARAMS)
        T = frames_sx(view, q_hand)[-1]
        grip = T[:3, :3] @ view.end_effector + T[:3, 3]
        off = grip - target[:3]                                   # from the span's centre
        along = ca.dot(target[4:7], off)                          # along its unit direction (zero for a point)
        half = target[7]
        # the squared part beyond its ends, as selections (which the compiled kernels' vector lanes know, batched.py;
        # fmax and fabs would leave the kernel scalar)
        past2 = ca.if_else(along > half, (along - half) ** 2, ca.if_else(along < -half, (along + half) ** 2, 0))
        d = (ca.sumsqr(off) - along ** 2 + past2) * target[3]     # squared distance / tolerance^2
        self._w, self._loads, self._body, self._tau, self._c, self._effort = w, loads, body, tau, c, effort
        self._q_hand, self._target, self._d = q_hand, target, d
        self._n = n
        self.node_val = ca.Function("node_val", [w, loads, body], [c])
        self.tau = ca.Function("tau", [w, loads, body], [tau])
        self.hand_jac = ca.Function("hand_jac", [q_hand, target, body], [d, ca.gradient(d, q_hand).T])
        # what each derivative kernel is derived from: its cache key in compiled.py
        mu, sw, lam = ca.SX.sym("mu", self.m), ca.SX.sym("sw"), ca.SX.sym("lam")
        self._mu, self._sw, self._lam = mu, sw, lam
        self._basis = ca.SX.sym("basis", 3, SUPPORT)
        node_base = ca.Function("node_base", [w, loads, mu, sw, body], [c, effort]).serialize()
        hand_base = ca.Function("hand_base", [q_hand, target, lam, body], [d]).serialize()
        self.recipes = {"node_val": node_base, "node_jac": node_base, "node_hess": node_base, "hand_jac": hand_base,
                        "hand_hess": hand_base}

    @cached_property
    def node_jac(self) -> ca.Function:
        return ca.Function("node_jac", [self._w, self._loads, self._body], [self._c, ca.jacobian(self._c, self._w)])

    @cached_property
    def _hessian_w(self) -> ca.SX:
        """The Hessian of mu.c + sw e in w."""
        return ca.hessian(ca.dot(self._mu, self._c) + self._sw * self._effort, self._w)[0]

    @cached_property
    def node_hess_w(self) -> ca.Function:
        """(w, loads, mu, sw, body) -> the Hessian of mu.c + sw e in w (where node_hess runs in the VM, the NLP
        takes it onto the control points itself: NLP._on_samples)."""
        return ca.Function("node_hess_w", [self._w, self._loads, self._mu, self._sw, self._body], [self._hessian_w])

    @cached_property
    def onto_sample(self) -> ca.Function:
        """basis (3, SUPPORT) -> dw/dz: w = [q, qd, qdd, y] from the sample's own decision variables z = [P, y], P
        its SUPPORT control points of every joint (joint-major); linear, its entries the basis (node_hess)."""
        n = self._n
        z = ca.SX.sym("z", SUPPORT * n + self._w.numel() - 3 * n)
        P = ca.reshape(z[:SUPPORT * n], SUPPORT, n)                  # column j: joint j's control points
        w_of_z = ca.vertcat(*[ca.vec(self._basis[k, :] @ P) for k in range(3)], z[SUPPORT * n:])
        return ca.Function("onto_sample", [self._basis], [ca.jacobian(w_of_z, z)])

    @cached_property
    def node_hess(self) -> ca.Function:
        # the Hessian in w taken onto the sample's own variables inside the kernel, as straight-line code once
        # compiled; where the kernel runs in the VM the NLP takes the same products in MX instead (NLP._on_samples)
        return ca.Function("node_hess", [self._w, self._loads, self._mu, self._sw, self._basis, self._body],
                           [on_own_variables(self.onto_sample(self._basis), self._hessian_w)])

    @cached_property
    def node_obj(self) -> ca.Function:
        return ca.Function("node_obj", [self._w, self._loads, self._body],
                           [self._effort, ca.gradient(self._effort, self._w)])

    @cached_property
    def hand_hess(self) -> ca.Function:
        return ca.Function("hand_hess", [self._q_hand, self._target, self._lam, self._body],
                           [self._lam * ca.hessian(self._d, self._q_hand)[0]])

    def compiled(self) -> dict[str, ca.Function]:
        """The kernels of COMPILED whose compiled C is in the disk cache (in compiled.py's "compiled" mode,
        compiled now; in "auto" mode, those missing are compiled in the background for a later build), each
        over batched.LANES samples per call."""
        return compiled.kernels({name: (self.recipes[name], lambda name=name: getattr(self, name), PER_SAMPLE[name])
                                 for name in COMPILED})

    def over(self, name: str, found: dict[str, ca.Function], n: int, parallel: tuple = ()
             ) -> Callable[..., list[ca.MX]]:
        """Kernel `name` mapped over `n` samples: called with the per-sample inputs side by side (n columns) and
        the shared ones once, it gives each output for the n samples side by side. From `found` (compiled(),
        LANES samples a call, the last call padded with copies of the last sample, whose outputs are dropped)
        where it is there, else the VM's per-sample kernel mapped with `parallel` (map's options). The same
        numbers either way. A compiled kernel runs serially: on two threads whole solves took as long, and the
        second core stays free for a re-solve's preview and race (docs/performance.md)."""
        def outputs(result: ca.MX | list[ca.MX] | tuple[ca.MX, ...]) -> list[ca.MX]:
            return list(result) if isinstance(result, (list, tuple)) else [result]
        if name not in found:
            vm = getattr(self, name).map(n, *parallel)
            return lambda *args: outputs(vm(*args))
        lib, per_sample = found[name], PER_SAMPLE[name]
        calls = -(-n // batched.LANES)
        pad = calls * batched.LANES - n
        widths = [lib.size2_out(o) // batched.LANES for o in range(lib.n_out())]
        width_in = [lib.size2_in(i) // batched.LANES for i in range(lib.n_in())]

        def mapped(*args: ca.MX) -> list[ca.MX]:
            padded = [ca.horzcat(a, ca.repmat(a[:, -w:], 1, pad)) if pad and each else a
                      for a, each, w in zip(args, per_sample, width_in)]
            return [out[:, :width * n] if pad else out for out, width in zip(outputs(lib.map(calls)(*padded)), widths)]
        return mapped
