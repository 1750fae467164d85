"""The compiled fusion against recorded results and against textbook formulas.

``tests/data/fusion_episodes.npz`` holds four kf episodes recorded with the fusion as it
was before the Cholesky-column rewrite, re-recorded with the lever-arm and latency terms
of issue 11 (``tests/data/make_fusion_fixture.py``): the samples
each step received and the estimate, covariance and counters it produced. Replaying the
samples must give the same estimate and covariance to 1e-10 (relative to each entry's
standard deviation) and exactly the same gate, update and reset counts.
"""

from pathlib import Path

import numpy as np
import pytest

from estimators import kernels as _k
from kambara_env.envs.env import KambaraEnv
from kambara_env.fusion.compiled import FLAG_JOSEPH, new_state
from kambara_env.fusion.kalman_kernels import kalman_update
from kambara_env.fusion.kernels import predict
from kambara_env.fusion.settings import LEGACY  # the settings the episodes were recorded with
from kambara_env.sensors._kernels import MAX_DIM
from tests.data.suites import FAULTY_POSITIONING as FAULTY

DATA = np.load(Path(__file__).parent / "data" / "fusion_episodes.npz")
EPISODES = {"thesis": "thesis", "positioning": "positioning", "motionpak": "motionpak",
            "faulty": FAULTY}
FULL_EVERY = 12


def _python_step(est, t, thrust, idx, times, values, valid):
    """The readable reference: the Python loop of kambara_env.envs.python_step.fuse
    (up to the last sample)."""
    for r in range(len(idx)):
        if not valid[r]:
            continue
        if times[r] > t + 1e-12:
            est.predict(thrust, times[r] - t)
            t = times[r]
        i = int(idx[r])
        est.update(i, values[r, :est.suite.sensors[i].dim], thrust)
    return t


def replay(name, compiled):
    d = {k.split("/", 1)[1]: DATA[k] for k in DATA.files if k.startswith(name + "/")}
    env = KambaraEnv(sensors=EPISODES[name], estimator="kf", estimator_config=LEGACY)
    est = env.estimator
    est.reset(d["x0"][:12], d["P0"][:12, :12])
    np.testing.assert_array_equal(est.filter.P, d["P0"])
    dt = float(d["dt"])
    starts = np.concatenate([[0], np.cumsum(d["n"])])
    out = []
    for k in range(len(d["n"])):
        a, b = starts[k], starts[k + 1]
        idx, times = d["idx"][a:b], d["times"][a:b]
        values, valid = d["values"][a:b], d["valid"][a:b]
        t, thrust = float(d["t"][k]), d["thrust"][k]
        est.nis_sum, est.nis_dof = 0.0, 0
        if compiled:
            assert est.fuse_compiled(t, dt, thrust, len(idx), idx, times, values, valid)
        else:
            tf = _python_step(est, t, thrust, idx, times, values, valid)
            est.predict(thrust, t + dt - tf)
        f = est.filter
        out.append((f.x.copy(), f.P.copy(), [f.n_steps, f.n_gated, f.n_resets,
                                             est.n_updates, est.nis_dof], est.nis_sum))
    return d, out


@pytest.mark.parametrize("compiled", [True, False], ids=["compiled", "python"])
@pytest.mark.parametrize("name", list(EPISODES))
def test_replay_equals_the_recorded_fusion(name, compiled):
    d, out = replay(name, compiled)
    assert len(out) >= 200
    for k, (x, P, counts, nis_sum) in enumerate(out):
        sd = np.sqrt(d["pdiag"][k])
        assert counts == d["counts"][k].tolist(), k  # the same gate and reset decisions
        np.testing.assert_allclose(x, d["x"][k], rtol=0, atol=1e-10 * (np.abs(d["x"][k]) + sd)
                                   .max(), err_msg=f"x, step {k}")
        np.testing.assert_allclose(np.diag(P), d["pdiag"][k], rtol=1e-10, atol=0)
        if (k + 1) % FULL_EVERY == 0:
            ref = d["pfull"][(k + 1) // FULL_EVERY - 1]
            # each entry to 1e-10 of sqrt(P_ii P_jj), the covariance's own scale
            assert np.all(np.abs(P - ref) <= 1e-10 * np.outer(sd, sd)), k
        assert nis_sum == pytest.approx(d["nis_sum"][k], rel=1e-10, abs=1e-12)
    # gated updates occur (the gate decisions are tested); the thesis episode has none
    # (3840 updates at the 0.9999 gate expect 0.4 by chance)
    assert out[-1][2][1] > 0 or name == "thesis"


def _sparse_problem(rng, n=16, l=4):
    """Random SPD P, H rows with 1, 2 or 7 nonzeros (as the sensors' H), diagonal R."""
    A = rng.standard_normal((n, n))
    P = A @ A.T / n + 0.1 * np.eye(n)
    H = np.zeros((l, n))
    for r in range(l):
        cols = rng.choice(n, size=(1, 2, 7)[r % 3], replace=False)
        H[r, cols] = rng.standard_normal(len(cols))
    R = np.diag(rng.uniform(0.05, 0.5, l))
    D = rng.standard_normal((l, 5)) * 0.1
    return P, H, R, D, rng.standard_normal(n), rng.standard_normal(l), rng.standard_normal(5)


def _load_update(P, H, R, D, x, z):
    n, l = len(x), len(z)
    st = new_state(2, n, 4)
    v = 1  # row 0 must stay untouched
    st["x"][v], st["P"][v] = x, P
    st["z"][v, :l], st["H"][v, :l], st["R"][v, :l, :l], st["D"][v, :l] = z, H, R, D
    return st, v


_WHITE = (np.zeros(8), np.zeros(8), -1)  # no quantised row (estimators.quantised): the white model


@pytest.mark.parametrize("joseph", [False, True])
@pytest.mark.parametrize("seed", range(5))
def test_cholesky_column_update_equals_the_textbook_update(seed, joseph):
    rng = np.random.default_rng(seed)
    P, H, R, D, x, z, u = _sparse_problem(rng)
    st, v = _load_update(P, H, R, D, x, z)
    nis, status = kalman_update(st[v], len(z), u, np.inf, joseph, *_WHITE)
    # textbook: K = P H' S^-1, x + K y, (I - K H) P (numpy, by hand)
    S = H @ P @ H.T + R
    K = P @ H.T @ np.linalg.inv(S)
    y = z - H @ x - D @ u
    assert status == _k.STATUS_OK
    assert nis == pytest.approx(y @ np.linalg.solve(S, y), rel=1e-12)
    np.testing.assert_allclose(st["x"][v], x + K @ y, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(st["P"][v], (np.eye(len(x)) - K @ H) @ P, rtol=1e-11, atol=1e-12)
    assert np.array_equal(st["P"][v], st["P"][v].T)  # exactly symmetric
    assert not st["x"][0].any() and not st["P"][0].any()


def test_update_gate_and_untouched_columns():
    rng = np.random.default_rng(7)
    P, H, R, D, x, z, u = _sparse_problem(rng)
    P[:, 12:] = P[12:, :] = 0.0  # states 12.. uncorrelated with the rest ...
    P[12:, 12:] = np.eye(4)
    H[:, 12:] = 0.0  # ... and not measured: their rows and columns must stay as they are
    S = H @ P @ H.T + R
    y = z - H @ x - D @ u
    nis = y @ np.linalg.solve(S, y)
    st, v = _load_update(P, H, R, D, x, z)
    assert kalman_update(st[v], len(z), u, nis * (1 - 1e-9), True, *_WHITE)[1] == _k.STATUS_GATED
    assert np.array_equal(st["x"][v], x) and np.array_equal(st["P"][v], P)
    assert kalman_update(st[v], len(z), u, nis * (1 + 1e-9), True, *_WHITE)[1] == _k.STATUS_OK
    assert np.array_equal(st["P"][v, 12:, 12:], np.eye(4)) and not st["P"][v, :12, 12:].any()
    assert np.array_equal(st["x"][v, 12:], x[12:])


def test_block_predict_equals_the_dense_product():
    # without the thrust-direction terms (tests/test_process_noise.py has them)
    env = KambaraEnv(sensors="motionpak", estimator="kf", estimator_config=LEGACY)
    env.reset(seed=3)
    est = env.estimator
    fusion = est._fusion[1] if "_fusion" in est.__dict__ else None
    if fusion is None:
        from kambara_env.fusion.compiled import CompiledFusion
        fusion = CompiledFusion.build(est, env.dt)
    tab, n = fusion.tables, est.n
    assert tab["nblocks"][0] > 0  # the block predict is the one under test
    rng = np.random.default_rng(0)
    A = rng.standard_normal((n, n))
    P = A @ A.T
    x = rng.standard_normal(n) * 0.3
    u = rng.uniform(-10, 10, 5)
    st = new_state(1, n, 4)
    st["x"][0], st["P"][0] = x, P
    k = 7
    assert predict(tab[0], st[0], k, u, True)
    F, gamma, Q = est._augmented_interval(k * fusion.delta)
    c = [np.cos(x[i]) for i in (6, 8, 10)]
    s = [np.sin(x[i]) for i in (6, 8, 10)]
    # R = Rz Ry Rx by hand; thrust T1, T2 along body x, T3..T5 along body -z
    Rx = np.array([[1, 0, 0], [0, c[0], -s[0]], [0, s[0], c[0]]])
    Ry = np.array([[c[1], 0, s[1]], [0, 1, 0], [-s[1], 0, c[1]]])
    Rz = np.array([[c[2], -s[2], 0], [s[2], c[2], 0], [0, 0, 1]])
    R = Rz @ Ry @ Rx
    B = est._model.b.copy()
    for q, row in enumerate((1, 3, 5)):
        B[row, :2] = R[q, 0] / est.params.mass
        B[row, 2:] = -R[q, 2] / est.params.mass
    x_ref = F @ x + gamma @ B @ u
    x_ref[10] = (x_ref[10] + np.pi) % (2 * np.pi) - np.pi
    np.testing.assert_allclose(st["x"][0], x_ref, rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(st["P"][0], F @ P @ F.T + Q, rtol=1e-12, atol=1e-13)
    assert st["flags"][0, FLAG_JOSEPH] == 0 and MAX_DIM == st["z"].shape[1]
