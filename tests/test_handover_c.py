"""Tests of the C-MuJoCo handover backend (:mod:`jaxtele.sim.handover_c`) and the shared tick.

References: hand-built minimum-jerk partner trajectories (closed form), the outcome rules of
:func:`jaxtele.sim.handover.handover_measures`, the controller tick called directly, and — in the
``slow`` comparison — the MJX backend on the same trials.

Default run: one controller compile for a batch of 3 (R→H base, H→R base, early verbal GO).
"""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jaxtele.sim import handover as H
from jaxtele.sim import handover_c as HC
from jaxtele.sim import partners as PT
from jaxtele.sim import trials as TR

from jaxtele.errors import NonFiniteError, RangeError, ShapeError, UnknownNameError

_trial = H.scripted_trial   # min-jerk reach from outside the operating space to inside


def _stack(trials):
    return jax.tree.map(lambda *x: np.stack(x), *trials)


@pytest.fixture(scope="module")
def c_runs():
    batch = _stack([
        _trial(H.R2H, 1.8, 0.55),              # Sp. 3 (1/2 human speed), visual trigger
        _trial(H.H2R, 1.8, 0.55),
        _trial(H.R2H, 1.8, 0.0, t0=1.6),       # verbal GO 1.6 s before the hand moves
    ])
    n0 = HC._tick_batch._cache_size()
    t0 = time.perf_counter()
    logs, res = H.rollout_handover(batch, backend="c")
    wall = time.perf_counter() - t0
    return (batch, jax.tree.map(np.asarray, logs), jax.tree.map(np.asarray, res),
            HC._tick_batch._cache_size() - n0, wall)


def test_c_base_r2h_delivers_into_the_hand(c_runs):
    batch, logs, res, _, _ = c_runs
    assert res.outcome[0] == H.H_SUCCESS
    # the object ends in the human hand (weld), the robot's fingers open
    assert np.linalg.norm(logs.obj[0, -1] - logs.hand[0, -1]) < 0.02
    assert res.max_torque_ratio[0] < H.SAFETY_FRACTION
    assert res.end_position_error[0] < 2 * H.EXCHANGE_TOL
    assert res.end_time_diff[0] > 0.0            # Sp. 3 is slower than the human
    # the human's min-jerk peak speed is at mid-reach: 0.3 + 0.45 s
    hv = np.linalg.norm(np.diff(logs.hand[0], axis=0), axis=-1)
    assert (np.argmax(hv) + 1) * H.DT_TICK == pytest.approx(0.75, abs=H.DT_TICK)


def test_c_h2r_takes_the_object(c_runs):
    _, logs, res, _, _ = c_runs
    assert res.outcome[1] == H.H_SUCCESS
    assert np.linalg.norm(logs.obj[1, -1] - logs.x_rob[1, -1]) < 0.03   # held by the fingers
    assert not logs.stopped[1].any()


def test_c_early_verbal_go_aborts_on_workspace(c_runs):
    _, logs, res, _, _ = c_runs
    assert res.outcome[2] == H.H_WORKSPACE
    k = np.argmax(logs.ws_fail[2])
    # aborted while the hand was still outside the operating space, before it started moving
    assert np.linalg.norm(logs.hand[2, k] - np.asarray(H.SHOULDER)) > H.WORKSPACE_RADIUS
    assert k * H.DT_TICK < 1.6


def test_c_controller_compiled_once_for_all_ticks(c_runs):
    batch, _, _, n_new, _ = c_runs
    assert batch.hand.shape[1] == 400
    assert n_new <= 1                 # one program for 400 ticks (0 if already cached)
    assert HC._tick_batch._cache_size() >= 1


def test_safety_latch_in_the_shared_tick():
    """ratio_prev >= SAFETY_FRACTION freezes the set-points at the measured q, and it stays latched."""
    tr = jax.tree.map(jnp.asarray, _trial(H.R2H, 0.9, 0.0, T=8, t0=0.0, start=(0.62, -0.10, 0.25)))
    K = H.tick_consts()
    p = H.trial_dmp(jax.tree.map(lambda x: jnp.asarray(x, jnp.float32), H.default_handover_dmp()), tr)
    tick = jax.jit(lambda c, k, q, r: H.controller_tick(K, p, c, k * H.DT_TICK, tr.hand[k],
                                                         tr.goal_noise[k], q, r, tr))
    c = H.init_controller(K, p, tr)
    q = K.q0
    c, o = tick(c, 0, q, jnp.float32(0.0))
    c, o = tick(c, 1, q, jnp.float32(0.0))
    assert not bool(o.stopped) and float(jnp.max(jnp.abs(c.qd))) > 0   # moving
    q_meas = q + 0.01
    c, o = tick(c, 2, q_meas, jnp.float32(0.96))
    assert bool(o.stopped)
    np.testing.assert_allclose(np.asarray(o.ctrl[:7]), np.asarray(q_meas), atol=1e-6)
    c, o2 = tick(c, 3, q_meas + 0.02, jnp.float32(0.1))
    assert bool(o2.stopped)
    np.testing.assert_allclose(np.asarray(o2.ctrl[:7]), np.asarray(q_meas), atol=1e-6)
    assert float(jnp.max(jnp.abs(c.qd))) == 0.0


def test_bad_arguments_raise_before_compiling():
    good = _stack([_trial(H.R2H, 1.8, 0.55, T=50)])
    n0 = HC._tick_batch._cache_size()
    t0 = time.perf_counter()
    with pytest.raises(UnknownNameError):
        H.rollout_handover(good, backend="gpu")
    with pytest.raises(ShapeError):
        H.rollout_handover(good._replace(hand=good.hand[0]), backend="c")
    with pytest.raises(ShapeError):
        H.rollout_handover(good._replace(tau=good.tau[:, None]), backend="c")
    with pytest.raises(RangeError):
        H.rollout_handover(good._replace(tau=good.tau * 0.0), backend="c")
    with pytest.raises(RangeError):
        H.rollout_handover(good._replace(direction=good.direction + 2), backend="c")
    with pytest.raises(NonFiniteError):
        H.rollout_handover(good._replace(t_trigger=good.t_trigger * np.nan), backend="c")
    with pytest.raises(RangeError):
        H.rollout_handover(good, backend="c", threads=0)
    partners = PT.sample_partners(jax.random.PRNGKey(0), 1)
    with pytest.raises(UnknownNameError):
        TR.run_handover_trials(jax.random.PRNGKey(0), None, partners, backend="warp")
    from jaxtele.tuning.studies import handover_study

    with pytest.raises(UnknownNameError):
        handover_study(1, backend="cuda")
    assert H.resolve_backend("auto") in ("c", "mjx")
    assert H.resolve_backend("auto") == ("c" if jax.default_backend() == "cpu" else "mjx")
    assert HC._tick_batch._cache_size() == n0
    assert time.perf_counter() - t0 < 5.0


@pytest.mark.slow   # one MJX compile of a 2-trial, 150-tick scan (minutes on the shared CPU)
def test_mjx_and_c_backends_agree():
    trials = _stack([_trial(H.R2H, 0.9, 0.4, T=150), _trial(H.H2R, 0.9, 0.4, T=150)])
    lc, rc = H.rollout_handover(trials, backend="c")
    lm, rm = H.rollout_handover(trials, backend="mjx")
    lc, lm = jax.tree.map(np.asarray, lc), jax.tree.map(np.asarray, lm)
    assert np.asarray(rc.outcome).tolist() == np.asarray(rm.outcome).tolist()
    err = np.linalg.norm(lc.x_rob - lm.x_rob, axis=-1)
    moved = np.linalg.norm(lc.x_rob[:, -1] - lc.x_rob[:, 0], axis=-1)
    assert np.all(moved > 0.05)                  # the robot did move
    assert err.max() < 0.005                     # float64 C vs float32 MJX, within 5 mm
    np.testing.assert_array_equal(lc.stopped, lm.stopped)
