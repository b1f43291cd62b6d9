# SPDX-License-Identifier: GPL-3.0-or-later
"""Inverse dynamics: RNEA against the paper's Lagrangian form, hand calculations, energy, loads, input checks."""
from __future__ import annotations

import numpy as np
import pytest

from solver import (
    Load, forward_kinematics, gravity_torque, inverse_dynamics, jacobian, kinetic_energy, mass_matrix,
    point_position, potential_energy,
)
from solver.lagrange import lagrange_inverse_dynamics, lagrange_mass_matrix

G = 9.81


def random_states(model, rng, n):
    q = rng.uniform(model.lower, model.upper, (n, model.n_dof))
    return q, rng.normal(0.0, 2.0, (n, model.n_dof)), rng.normal(0.0, 10.0, (n, model.n_dof))


MIXED_LOADS = (
    Load(link=21, point=(0.075, 0.0, 0.0), mass=2.5),
    Load(link=21, point=(0.05, 0.01, -0.02), force=(10.0, -40.0, 5.0), moment=(1.0, -2.0, 0.5)),
    Load(link=18, point=(0.01, 0.02, 0.03), force=(3.0, -2.0, 7.0), moment=(0.2, 0.1, -0.3), frame="link"),
    Load(link=12, point=(0.1, 0.05, 0.0), force=(0.0, -30.0, 20.0), mass=1.0),
    Load(link=7, moment=(5.0, 0.0, -4.0), frame="link"),
)


@pytest.mark.parametrize("loads", [(), MIXED_LOADS], ids=["unloaded", "loaded"])
def test_rnea_matches_lagrangian_on_random_states(model, rng, loads):
    q, qd, qdd = random_states(model, rng, 120)
    tau = inverse_dynamics(model, q, qd, qdd, loads)
    ref = lagrange_inverse_dynamics(model, q, qd, qdd, loads)
    scale = np.maximum(np.abs(ref).max(axis=1, keepdims=True), 1.0)
    assert np.all(np.abs(tau - ref) <= 1e-9 * scale)


def test_mass_matrix(model, rng):
    for q in rng.uniform(model.lower, model.upper, (5, model.n_dof)):
        M = mass_matrix(model, q)
        assert np.allclose(M, lagrange_mass_matrix(model, q), rtol=1e-10, atol=1e-12)
        assert np.allclose(M, M.T, atol=1e-12)
        assert np.linalg.eigvalsh(M).min() > 0.0
        # M qdd is the part of the torque linear in qdd
        qdd = rng.normal(size=model.n_dof)
        zero = np.zeros(model.n_dof)
        lin = inverse_dynamics(model, q, zero, qdd, stiffness=False) - gravity_torque(model, q)
        assert np.allclose(lin, M @ qdd, atol=1e-10)


def _forearm_horizontal(model):
    q = np.zeros(model.n_dof)
    q[model.joint_index("elbow_flexion") - 1] = np.pi / 2
    return q


def test_gravity_torque_by_hand(model):
    """Upper arm hanging, forearm horizontal forward: elbow and shoulder hold forearm + hand (rig data)."""
    q = _forearm_horizontal(model)
    forearm, hand = 1.215 * 0.1235, 0.4575 * (0.270 + 0.0687)        # mass x horizontal lever, kg m
    expected = G * (forearm + hand)
    tau = gravity_torque(model, q)
    assert tau[model.joint_index("elbow_flexion") - 1] == pytest.approx(expected, rel=1e-9)
    # the elbow is straight below the shoulder, so shoulder flexion carries the same moment
    assert tau[model.joint_index("shoulder_flexion") - 1] == pytest.approx(expected, rel=1e-9)
    # no torque about the forearm's long axis or in the wrist's deviation plane... but the wrist holds the hand
    assert tau[model.joint_index("forearm_pronation") - 1] == pytest.approx(0.0, abs=1e-12)
    wrist = tau[model.joint_index("wrist_abduction") - 1]
    assert abs(wrist) == pytest.approx(G * 0.4575 * 0.0687, rel=1e-9)
    # a 1 kg mass in the grip adds m g times its lever (0.270 + 0.075 m) at the elbow
    loaded = inverse_dynamics(model, q, np.zeros(21), np.zeros(21), [Load(21, model.end_effector, mass=1.0)],
                              stiffness=False)
    assert loaded[17] - tau[17] == pytest.approx(G * 1.0 * 0.345, rel=1e-9)


def test_hand_force_is_minus_jacobian_transpose(model, rng):
    zero = np.zeros(model.n_dof)
    for q in rng.uniform(model.lower, model.upper, (5, model.n_dof)):
        F, M = rng.normal(0, 50, 3), rng.normal(0, 5, 3)
        J = jacobian(model, q, 21, model.end_effector)
        base = inverse_dynamics(model, q, zero, zero)
        with_force = inverse_dynamics(model, q, zero, zero, [Load(21, model.end_effector, force=F)])
        assert np.allclose(with_force - base, -J.T @ np.r_[F, 0, 0, 0], atol=1e-10)
        with_moment = inverse_dynamics(model, q, zero, zero, [Load(21, model.end_effector, moment=M)])
        assert np.allclose(with_moment - base, -J.T @ np.r_[0, 0, 0, M], atol=1e-10)
        # a force on the forearm affects only the joints proximal to it
        Jf = jacobian(model, q, 19, (0.0, 0.0, 0.1))
        on_forearm = inverse_dynamics(model, q, zero, zero, [Load(19, (0.0, 0.0, 0.1), force=F)])
        assert np.allclose(on_forearm - base, -np.r_[Jf[:3].T @ F, np.zeros(2)], atol=1e-10)


def test_link_frame_load_turns_with_the_link(model, rng):
    q, qd, qdd = random_states(model, rng, 1)
    R = forward_kinematics(model, q[0])[18][:3, :3]
    F, M = np.array([5.0, -20.0, 3.0]), np.array([0.3, 0.0, -1.0])
    world = inverse_dynamics(model, q, qd, qdd, [Load(18, (0.01, 0.02, 0.0), F, M, frame="world")])
    link = inverse_dynamics(model, q, qd, qdd, [Load(18, (0.01, 0.02, 0.0), R.T @ F, R.T @ M, frame="link")])
    assert np.allclose(world, link, atol=1e-10)


def test_stiffness_term_alone(model, rng):
    q, qd, qdd = random_states(model, rng, 10)
    diff = inverse_dynamics(model, q, qd, qdd) - inverse_dynamics(model, q, qd, qdd, stiffness=False)
    assert np.allclose(diff, (q - model.neutral) * model.stiffness, atol=1e-10)
    # by hand: 0.1 rad of lumbar flexion against 60 N m/rad needs 6 N m more flexor torque
    q0 = np.zeros(model.n_dof)
    q1 = q0.copy()
    q1[1] = 0.1
    z = np.zeros(model.n_dof)
    springs = inverse_dynamics(model, q1, z, z) - inverse_dynamics(model, q1, z, z, stiffness=False)
    assert springs[1] == pytest.approx(6.0) and np.allclose(np.delete(springs, 1), 0.0)


def test_held_mass_is_its_weight_at_rest_and_adds_inertia_in_motion(model, rng):
    zero = np.zeros(model.n_dof)
    p = (0.075, 0.0, 0.0)
    for q in rng.uniform(model.lower, model.upper, (5, model.n_dof)):
        held = inverse_dynamics(model, q, zero, zero, [Load(21, p, mass=3.0)])
        weight = inverse_dynamics(model, q, zero, zero, [Load(21, p, force=3.0 * model.gravity)])
        assert np.allclose(held, weight, atol=1e-10)
        # accelerating from rest: the mass also needs J^T m a with a = Jv qdd
        qdd = rng.normal(0, 3, model.n_dof)
        Jv = jacobian(model, q, 21, p)[:3]
        extra = (inverse_dynamics(model, q, zero, qdd, [Load(21, p, mass=3.0)])
                 - inverse_dynamics(model, q, zero, qdd, [Load(21, p, force=3.0 * model.gravity)]))
        assert np.allclose(extra, Jv.T @ (3.0 * (Jv @ qdd)), atol=1e-9)


def test_power_integral_equals_energy_change(model, rng):
    """Along a smooth trajectory without loads or springs, the integral of tau . qd is the change of T + V."""
    n, samples = model.n_dof, 4001
    t = np.linspace(0.0, 1.0, samples)
    q0 = 0.5 * (model.lower + model.upper)
    amp = 0.3 * (model.upper - model.lower) / 2
    freq, phase = rng.uniform(0.3, 1.2, n), rng.uniform(0, 2 * np.pi, n)
    w = 2 * np.pi * freq
    q = q0 + amp * np.sin(np.outer(t, w) + phase)
    qd = amp * w * np.cos(np.outer(t, w) + phase)
    qdd = -amp * w ** 2 * np.sin(np.outer(t, w) + phase)
    tau = inverse_dynamics(model, q, qd, qdd, stiffness=False)
    power = np.sum(tau * qd, axis=1)
    h = t[1] - t[0]
    work = h / 3 * (power[0] + power[-1] + 4 * power[1:-1:2].sum() + 2 * power[2:-1:2].sum())   # Simpson
    energy = kinetic_energy(model, q, qd) + potential_energy(model, q)
    assert abs(work - (energy[-1] - energy[0])) < 1e-8 * max(1.0, np.abs(power).max())
    assert np.abs(power).max() > 1.0                      # the trajectory really does work


def test_kinetic_energy_is_half_qd_m_qd(model, rng):
    q, qd, _ = random_states(model, rng, 3)
    for i in range(3):
        assert kinetic_energy(model, q[i], qd[i]) == pytest.approx(0.5 * qd[i] @ mass_matrix(model, q[i]) @ qd[i],
                                                                   rel=1e-10)


def test_potential_energy_by_hand(model):
    q = np.zeros(model.n_dof)
    coms = [point_position(model, q, l.index, l.com) for l in model.links if l.mass > 0]
    masses = [l.mass for l in model.links if l.mass > 0]
    assert potential_energy(model, q) == pytest.approx(G * sum(m * c[1] for m, c in zip(masses, coms)))


def test_batch_and_single_agree(model, rng):
    q, qd, qdd = random_states(model, rng, 4)
    batch = inverse_dynamics(model, q, qd, qdd, MIXED_LOADS)
    for i in range(4):
        assert np.allclose(inverse_dynamics(model, q[i], qd[i], qdd[i], MIXED_LOADS), batch[i], atol=1e-12)


def test_input_errors(model):
    z = np.zeros(model.n_dof)
    with pytest.raises(ValueError, match=r"q must have shape \(21,\)"):
        inverse_dynamics(model, np.zeros(20), z, z)
    with pytest.raises(ValueError, match=r"qd has a non-finite value at sample 0, joint 18 \(elbow_flexion\)"):
        bad = z.copy()
        bad[17] = np.nan
        inverse_dynamics(model, z, bad, z)
    with pytest.raises(ValueError, match="same shape"):
        inverse_dynamics(model, z, np.zeros((2, 21)), np.zeros((2, 21)))
    with pytest.raises(ValueError, match="link 22 does not exist"):
        inverse_dynamics(model, z, z, z, [Load(link=22)])
    with pytest.raises(ValueError, match="must be a solver.Load"):
        inverse_dynamics(model, z, z, z, [{"link": 21}])
    with pytest.raises(ValueError, match="Load.frame"):
        Load(frame="hand")
    with pytest.raises(ValueError, match="Load.mass"):
        Load(mass=-1.0)
    with pytest.raises(ValueError, match="Load.force is not finite"):
        Load(force=(0.0, np.inf, 0.0))
    with pytest.raises(ValueError, match="Load.point must be 3 numbers"):
        Load(point=(0.0, 0.0))
    with pytest.raises(ValueError, match="Load.link"):
        Load(link=0)
    with pytest.raises(ValueError, match="q must be an array of numbers"):
        forward_kinematics(model, ["a"] * 21)
    with pytest.raises(ValueError, match="point must be 3 finite numbers"):
        point_position(model, z, 21, (0.0, np.nan, 0.0))
    with pytest.raises(ValueError, match="link must be an integer from 0 to 21"):
        jacobian(model, z, 22)


def test_jacobian_against_finite_differences(model, rng):
    q = rng.uniform(model.lower, model.upper)
    J = jacobian(model, q, 21, model.end_effector)
    assert J.shape == (6, 21)
    h = 1e-6
    for i in range(model.n_dof):
        dq = np.zeros(model.n_dof)
        dq[i] = h
        dp = (point_position(model, q + dq, 21, model.end_effector)
              - point_position(model, q - dq, 21, model.end_effector)) / (2 * h)
        assert np.allclose(J[:3, i], dp, atol=1e-7)
        R1, R0 = forward_kinematics(model, q + dq)[21][:3, :3], forward_kinematics(model, q - dq)[21][:3, :3]
        W = (R1 - R0) / (2 * h) @ forward_kinematics(model, q)[21][:3, :3].T       # skew(angular velocity)
        assert np.allclose(J[3:, i], [W[2, 1], W[0, 2], W[1, 0]], atol=1e-7)
    assert jacobian(model, q, 9).shape == (6, 9)



def test_jacobians_of_many_postures_equal_each_postures_own(model, rng):
    from solver.kinematics import jacobians
    Q = rng.uniform(model.lower, model.upper, (5, model.n_dof))
    J = jacobians(model, Q, 21, model.end_effector)
    assert J.shape == (5, 6, 21)
    assert all(np.array_equal(J[k], jacobian(model, q, 21, model.end_effector)) for k, q in enumerate(Q))
    assert jacobians(model, Q, 9).shape == (5, 6, 9)
