"""The shared checks of the compiled kernels: the Cholesky factor of
:mod:`estimators.kernel_checks`, the fusion kernels' guard for a state record without its
``n``, and the jit option that compiles the fusion kernels without reference counting."""

import math

import numba
import numpy as np
import pytest

from estimators import kernels as _k
from kambara_env.envs.env import KambaraEnv
from kambara_env.fusion.compiled import new_state
from kambara_env.fusion.records import OVERLOAD_OPTIONS
from kambara_env.sensors._kernels import MAX_DIM


def _random_matrix(rng, n, pd):
    M = rng.standard_normal((n, n + 2))
    S = M @ M.T * 10.0 ** rng.uniform(-6, 6)
    if not pd:  # push one direction negative: the smallest eigenvalue below zero
        w, V = np.linalg.eigh(S)
        w[0] = -abs(w[-1]) * rng.uniform(1e-3, 1.0)
        S = (V * w) @ V.T
        S = 0.5 * (S + S.T)
    return S


@pytest.mark.parametrize("n", [1, 2, 3, 7, 16])
def test_cholesky_equals_numpy_and_reads_the_lower_triangle_only(n):
    rng = np.random.default_rng(n)
    for _ in range(20):
        S = _random_matrix(rng, n, pd=True)
        A = np.tril(S) + np.triu(rng.standard_normal((n, n)) * 1e3, 1)  # garbage above
        assert _k._cholesky_lower(A, n)
        L = np.linalg.cholesky(S)
        np.testing.assert_allclose(np.tril(A), L, rtol=1e-9, atol=1e-12 * math.sqrt(S.max()))


def test_cholesky_factor_of_a_block_and_hand_computed_values():
    A = np.full((4, 4), np.nan)  # only A[:2, :2]'s lower triangle is read
    A[0, 0], A[1, 0], A[1, 1] = 4.0, 2.0, 5.0  # [[4, 2], [2, 5]] = L L', L = [[2, 0], [1, 2]]
    assert _k._cholesky_lower(A, 2)
    assert (A[0, 0], A[1, 0], A[1, 1]) == (2.0, 1.0, 2.0)
    assert np.isnan(A[2:]).all() and np.isnan(A[:, 2:]).all()


@pytest.mark.parametrize("n", [2, 5, 16])
def test_cholesky_rejects_what_has_a_negative_eigenvalue(n):
    rng = np.random.default_rng(100 + n)
    for _ in range(20):
        S = _random_matrix(rng, n, pd=False)
        assert np.linalg.eigvalsh(S)[0] < 0.0
        assert not _k._cholesky_lower(S.copy(), n)
    S = np.eye(n)
    S[n - 1, n - 1] = np.nan
    assert not _k._cholesky_lower(S, n)


def test_a_state_record_without_n_is_refused_with_a_clear_error():
    env = KambaraEnv(estimator="kf")
    env.reset(seed=3)
    action = np.zeros(env.action_space.shape)
    env.step(action)
    fusion = env.estimator._fusion[1]
    x_before = fusion.state["x"][fusion.row].copy()
    fusion.state["n"][fusion.row] = 0  # as a record built with np.zeros, not new_state
    with pytest.raises(ValueError, match=r"field 'n' = 0, expected 16 \(the number of states"):
        env.step(action)
    np.testing.assert_array_equal(fusion.state["x"][fusion.row], x_before)  # nothing fused
    with pytest.raises(ValueError, match=r"field 'n' = 0, expected 16"):  # the filter's API
        env.estimator.fuse_compiled(env.t, env.dt, np.zeros(5), 0, np.zeros(0, np.int64),
                                    np.zeros(0), np.zeros((0, MAX_DIM)), np.zeros(0, bool))


def _no_refcount_pair(options):
    @numba.njit(**options)
    def inner(a, k):
        a[k] += 1.0

    @numba.njit(**options)
    def outer(st):
        inner(st.x, 0)
        inner(st.xgood, 1)
        return st.x[0]

    st = new_state(1, 4, 2)
    assert outer(st[0]) == 1.0
    return "\n".join(inner.inspect_llvm().values())  # the callee of the record fields


def test_the_fusion_kernels_compile_without_reference_counting():
    # records.KERNEL_OPTIONS uses numba's private ``_nrt`` option (numba 0.68 has no public
    # one): if numba drops it, njit raises on the unknown option; if it stops having its
    # effect, a function called with record fields gets its reference-count calls back.
    assert OVERLOAD_OPTIONS["_nrt"] is False
    assert "NRT_" not in _no_refcount_pair(OVERLOAD_OPTIONS)
    assert "NRT_decref" in _no_refcount_pair({**OVERLOAD_OPTIONS, "_nrt": True})  # control
