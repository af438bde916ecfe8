"""Neural-network EKF (core.nekf; paper §6, eqs. 3-5; docs/algorithms.md E) on the seeded cases of
bench/estimation_cases.py. Real torch, no mocks."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.stats import chi2

from swarm_tracking.core.ekf import EkfNoise, TargetTrackingEkf
from swarm_tracking.core.geometry import wrap_angle
from swarm_tracking.core.nekf import NekfConfig, NeuralEkf

# The benchmark's simulator lives with the benchmarks (bench/estimation_cases.py).
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
from estimation_cases import CaseSettings, simulate  # noqa: E402

TICK = 0.05


def feed(filt, run, log=None):
    """Run one CaseRun through a filter; optionally log (state, P, innovation) per tick."""
    for k in range(len(run.measurements)):
        if k > 0:
            filt.predict(run.wheel_speeds[k], run.tick)
        filt.update_target(*run.measurements[k])
        if log is not None:
            log.append((filt.x, filt.P, filt.last_innovation))
    return filt


def assert_symmetric_pd(P):
    np.testing.assert_allclose(P, P.T, atol=1e-12)
    assert np.linalg.eigvalsh(P).min() > 0.0


def test_network_output_held_at_zero_gives_the_ekf_estimates():
    """Frozen network (no learning) whose output layer is zero: the augmented filter is the
    plain EKF, state and covariance, to float tolerance (the algebra of eq. 3-5 with w)."""
    run = simulate("manoeuvre", 3, CaseSettings(duration=10.0))
    ekf_log, nekf_log = [], []
    feed(TargetTrackingEkf(), run, ekf_log)
    nekf = feed(NeuralEkf(config=NekfConfig(freeze=True)), run, nekf_log)
    assert np.all(nekf.last_correction == 0.0)
    for (x_e, P_e, _), (x_n, P_n, _) in zip(ekf_log, nekf_log):
        np.testing.assert_allclose(x_n[:7], x_e, rtol=0, atol=1e-10)
        np.testing.assert_allclose(P_n[:7, :7], P_e, rtol=0, atol=1e-10)


def test_filter_is_consistent_without_mismatch():
    """NEES of the relative target estimate (position and velocity in base_link: what the
    measurements inform) over 8 seeded runs of the no-mismatch case, with the filter given the
    simulation's noise: its run average lies in the two-sided 95 % band, and so does the
    per-tick average on most ticks."""
    noise = EkfNoise(
        wheel_speed_std=0.02 / math.sqrt(2.0),
        pose_drift_std=(1e-4, 1e-4, 1e-4),
        target_accel_std=0.002,
        range_std=0.05,
        bearing_std=0.02,
    )
    runs, dim = 8, 4
    nees = []
    for seed in range(runs):
        run = simulate("none", seed, CaseSettings(duration=20.0))
        log = []
        feed(NeuralEkf(noise=noise), run, log)
        per_tick = []
        for (x, P, _), truth in zip(log, run.true_target_base):
            error = x[3:7] - truth
            per_tick.append(error @ np.linalg.solve(P[3:7, 3:7], error))
        nees.append(per_tick)
    mean_per_tick = np.mean(np.array(nees)[:, 40:], axis=0)  # after 2 s
    low, high = chi2.ppf(0.025, runs * dim) / runs, chi2.ppf(0.975, runs * dim) / runs
    assert low <= mean_per_tick.mean() <= high
    assert np.mean((mean_per_tick >= low) & (mean_per_tick <= high)) > 0.8


@pytest.mark.parametrize("seed", range(3))
def test_under_wheel_radius_mismatch_the_weights_learn_it_and_the_innovation_shrinks(seed):
    """True wheels 10 % larger than the nominal: the filter's weights move, the learnt wheel
    correction becomes ~ +10 % of the wheel speed, and the innovation's systematic part (its
    1 s means, white noise averaged out) shrinks over the run and ends below the EKF's."""
    run = simulate("wheel_radius", seed, CaseSettings(duration=40.0))

    def windowed_innovation(filt):
        log = []
        feed(filt, run, log)
        z = np.array([inn if inn is not None else (0.0, 0.0) for *_, inn in log]) / (0.05, 0.02)
        means = z[: len(z) // 20 * 20].reshape(-1, 20, 2).mean(axis=1)
        return np.linalg.norm(means, axis=1)

    nekf = NeuralEkf()
    initial = nekf.weights
    nekf_innovation = windowed_innovation(nekf)
    ekf_innovation = windowed_innovation(TargetTrackingEkf())
    assert np.linalg.norm(nekf.weights - initial) > 0.1
    for w in (2.0, 5.0, 8.0):
        assert nekf.wheel_speed_correction([w, -w, 0.5 * w])[0] / w == pytest.approx(0.10, abs=0.03)
    early, late = nekf_innovation[1:11].mean(), nekf_innovation[-10:].mean()
    assert late < early
    assert late < 0.8 * ekf_innovation[-10:].mean()


def test_no_learning_from_still_wheels_and_no_target():
    """Bias-free network: standing wheels get no correction; without a target the target block
    is silent."""
    nekf = feed(NeuralEkf(), simulate("wheel_radius", 0, CaseSettings(duration=20.0)))
    np.testing.assert_array_equal(nekf.wheel_speed_correction([0.0, 0.0, 0.0]), 0.0)
    fresh = NeuralEkf()
    fresh.predict([3.0, -2.0, 1.0], TICK)
    assert np.all(fresh.last_correction[3:] == 0.0)


weights = st.lists(st.floats(-1.0, 1.0), min_size=80, max_size=80).map(np.array)  # the larger (per_wheel) layout
states = st.tuples(
    st.floats(-5, 5),
    st.floats(-5, 5),
    st.floats(-math.pi, math.pi),
    st.floats(-4, 4),
    st.floats(-4, 4),
    st.floats(-1, 1),
    st.floats(-1, 1),
).map(np.array)
wheel_speeds = st.tuples(*[st.floats(-15, 15)] * 3).map(np.array)


@pytest.mark.parametrize(
    "config",
    [
        NekfConfig(),
        NekfConfig(jacobian="autograd"),
        NekfConfig(per_wheel=True),
        NekfConfig(per_wheel=True, jacobian="autograd"),
    ],
    ids=["analytic", "autograd", "per_wheel_analytic", "per_wheel_autograd"],
)
@settings(max_examples=10, deadline=None)
@given(x7=states, w_all=weights, u=wheel_speeds)
def test_prediction_jacobian_matches_finite_differences(config, x7, w_all, u):
    """F + d(x_uNet)/dx of eq. 3, including d NN / d w (closed form, or torch autograd), against
    central differences of the full prediction f_true + NN; shared and per-wheel networks."""
    nekf = NeuralEkf(config=config)
    nekf.has_target = True
    x = np.r_[x7, w_all[: nekf.net.size]]

    def predicted(state):
        x_next, F, _ = nekf.motion_model(state, u, TICK)
        delta, d_delta = nekf.prediction_correction(state, u, TICK)
        return x_next + delta, F + d_delta

    _, jacobian = predicted(x)
    h = 1e-6
    for i in range(len(x)):
        step = np.zeros(len(x))
        step[i] = h
        diff = predicted(x + step)[0] - predicted(x - step)[0]
        diff[2] = wrap_angle(diff[2])
        np.testing.assert_allclose(jacobian[:, i], diff / (2 * h), atol=1e-6)


@pytest.mark.parametrize("wheel_nets", [1, 3])
@settings(max_examples=40, deadline=None)
@given(w_all=weights, u=wheel_speeds, v=st.tuples(st.floats(-2, 2), st.floats(-2, 2)).map(np.array))
def test_closed_form_network_jacobians_equal_torch_autograd(wheel_nets, w_all, u, v):
    """CorrectionMlp.evaluate_analytic (numpy, the default) against torch autograd of the torch
    network (CorrectionMlp.forward): outputs and both Jacobians to float64 rounding."""
    from swarm_tracking.core.nekf import CorrectionMlp

    net = CorrectionMlp(8, wheel_nets)
    w = w_all[: net.size]
    for a, b in zip(net.evaluate_analytic(w, u / 10, v), net.evaluate(w, u / 10, v), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)


@settings(max_examples=30, deadline=None)
@given(
    st.lists(
        st.tuples(wheel_speeds, st.floats(0.3, 6.0), st.floats(-4, 4), st.booleans(), st.floats(0.01, 0.2)),
        min_size=1,
        max_size=40,
    )
)
def test_covariance_stays_symmetric_positive_definite_and_heading_wrapped(sequence):
    nekf = NeuralEkf()
    for u, rho, bearing, observe, dt in sequence:
        nekf.predict(u, dt)
        if observe:
            nekf.update_target(rho, bearing)
        assert np.all(np.isfinite(nekf.x))
        assert -math.pi <= nekf.pose[2] < math.pi
        assert_symmetric_pd(nekf.P)


def test_runs_are_reproducible():
    run = simulate("slip", 1, CaseSettings(duration=5.0))
    a, b = feed(NeuralEkf(), run), feed(NeuralEkf(), run)
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.P, b.P)


def test_evidence_gate_stays_closed_without_mismatch_and_opens_under_it():
    """Evidence-gated Q_w (core.nekf): with a consistent model the wheel block's learnt
    correction stays within its uncertainty of zero (gate closed nearly always, correction
    under 1 %); a 10 % wheel-radius error opens the wheel gate on a good part of the run."""

    def gate_log(case):
        nekf, gates = NeuralEkf(), []
        run = simulate(case, 0, CaseSettings(duration=20.0))
        for k in range(len(run.measurements)):
            if k > 0:
                nekf.predict(run.wheel_speeds[k], run.tick)
            nekf.update_target(*run.measurements[k])
            gates.append(nekf.evidence_blocks.copy())
        return nekf, np.array(gates)

    consistent, closed = gate_log("none")
    assert np.mean(closed[:, 0] > 0.0) < 0.05
    assert abs(consistent.wheel_speed_correction([5.0, -5.0, 2.5])[0] / 5.0) < 0.01
    _, opened = gate_log("wheel_radius")
    assert np.mean(opened[:, 0] > 0.0) > 0.05  # 14 % of the ticks measured (seed 0)


def test_per_target_models_keep_each_targets_learnt_motion_across_switches():
    """``per_target`` (core.nekf): the target block learnt on one class id is stored when the filter
    switches to another id (which starts from the prior), and restored, weights and covariance, when
    the first id is followed again; the wheel block is one model throughout. Shared (the default),
    the second target inherits the first one's learnt block."""
    run = simulate("manoeuvre", 0, CaseSettings(duration=20.0))
    half = len(run.measurements) // 2

    def follow(filt, ids):
        for k, target_id in ids:
            if k > 0:
                filt.predict(run.wheel_speeds[k], run.tick)
            filt.update_target(*run.measurements[k], target_id=target_id)

    nekf = NeuralEkf(config=NekfConfig(per_target=True))
    block = np.arange(7 + nekf.net.target_block.start, 7 + nekf.net.target_block.stop)
    prior = nekf.weights[nekf.net.target_block].copy()
    follow(nekf, [(k, 0) for k in range(half)])
    learnt, learnt_cov = nekf.x[block], nekf.P[np.ix_(block, block)]
    assert np.linalg.norm(learnt - prior) > 1e-3  # the manoeuvre was learnt into the block
    follow(nekf, [(half, 1)])  # another target: its own block, from the prior, uncorrelated
    np.testing.assert_array_equal(nekf.x[block], prior)
    others = np.setdiff1d(np.arange(len(nekf.x)), block)
    assert np.all(nekf.P[np.ix_(block, others)] == 0.0)
    follow(nekf, [(half + 1, 0)])  # back: what was learnt on target 0 is restored
    np.testing.assert_array_equal(nekf.x[block], learnt)
    # (its covariance as stored at the switch: one prediction's Q_w later, < 1 %)
    np.testing.assert_allclose(nekf.P[np.ix_(block, block)], learnt_cov, rtol=0.01, atol=1e-9)
    assert set(nekf.target_models) == {1}

    shared = NeuralEkf()
    follow(shared, [(k, 0) for k in range(half)])
    before = shared.weights[shared.net.target_block].copy()
    follow(shared, [(half, 1)])
    np.testing.assert_array_equal(shared.weights[shared.net.target_block], before)
