"""The cache of derived Functions: built once per source, loaded after, keyed by source;
mapped stage functions on threads."""
import casadi as ca
import numpy as np
import pytest

from conftest import variant
from hysteresis_ocp import codegen
from hysteresis_ocp.config.loader import ConfigError
from hysteresis_ocp.ocp import MultipleShooting, tracking_problem


def _source(c):
    x = ca.SX.sym("x", 3)
    return x, ca.Function("src", [x], [c * ca.sin(x) * x[0]])


def test_a_derived_function_is_built_once_then_loaded_with_the_same_values(tmp_path, monkeypatch):
    monkeypatch.setenv("HOCP_CACHE", str(tmp_path))
    monkeypatch.setattr(codegen, "_DERIVED", {})
    x, src = _source(2.0)
    builds = []

    def build():
        builds.append(1)
        return ca.Function("src_jac", [x], [ca.jacobian(src(x), x)])

    first = codegen.derived("jac", src, build)
    assert len(builds) == 1 and len(list(tmp_path.glob("jac-*.casadi"))) == 1
    codegen._DERIVED.clear()                       # a new process: only the file is left
    again = codegen.derived("jac", src, build)
    assert len(builds) == 1
    z = np.array([0.3, -1.2, 2.0])
    np.testing.assert_array_equal(np.array(again(z)), np.array(first(z)))
    np.testing.assert_allclose(np.array(first(z)), np.array(ca.Function(
        "ref", [x], [ca.jacobian(2.0 * ca.sin(x) * x[0], x)])(z)), rtol=1e-15)


def test_another_source_gets_its_own_entry(tmp_path, monkeypatch):
    monkeypatch.setenv("HOCP_CACHE", str(tmp_path))
    monkeypatch.setattr(codegen, "_DERIVED", {})
    built = []
    for c in (2.0, 3.0):
        x, src = _source(c)
        f = codegen.derived("jac", src, lambda: built.append(c) or ca.Function(
            "src_jac", [x], [ca.jacobian(src(x), x)]))
        z = np.array([0.5, 0.1, -0.7])
        np.testing.assert_allclose(np.array(f(z)).diagonal()[1:],
                                   c * np.cos(z[1:]) * z[0], rtol=1e-14)
    assert built == [2.0, 3.0] and len(list(tmp_path.glob("jac-*.casadi"))) == 2


def test_threads_change_the_time_not_the_numbers(monkeypatch):
    """The direct solver's stage maps on 1 and 2 threads: the same solution to the bit."""
    cfg = variant(material={"grid": {"n_coercive": 2, "n_interaction": 8}},
                  protocol={"magnetization": None}, numerics={"substeps": 1})
    runs = []
    for threads in ("1", "2"):
        monkeypatch.setenv("HOCP_THREADS", threads)
        r = MultipleShooting(tracking_problem(cfg, 1000, amplitude=20e-6, periods=2)).solve()
        assert r.success, r.status
        runs.append(r)
    np.testing.assert_array_equal(runs[0].u, runs[1].u)
    assert runs[0].iterations == runs[1].iterations


def test_a_bad_thread_count_is_a_config_error(monkeypatch):
    for bad in ("0", "two", "-1"):
        monkeypatch.setenv("HOCP_THREADS", bad)
        with pytest.raises(ConfigError, match="HOCP_THREADS"):
            codegen.eval_threads()
    monkeypatch.setenv("HOCP_THREADS", "3")
    assert codegen.eval_threads() == 3


@pytest.mark.parametrize("n", [0, 1, 5, 8, 1500])
def test_the_accumulator_is_bitwise_one_mapaccum(n):
    """Runs of power-of-two lengths (here at most 4) give one mapaccum(n)'s numbers."""
    s, u, p = ca.SX.sym("s", 2), ca.SX.sym("u", 2), ca.SX.sym("p")
    f = ca.Function("step", [s, u, p], [ca.vertcat(s[1], ca.sin(s[0]) + 0.9 * s[1] + u[0]),
                                        s[0] * u[1] + p])
    acc = codegen.Accumulator(f, longest=4)
    rng = np.random.default_rng(n)
    inputs = (rng.normal(size=(2, n)), rng.normal(size=(1, n)))
    S, Y = acc.run([0.3, -0.2], *inputs, keep_states=True)
    assert S.shape == (2, n) and Y.shape == (1, n)
    last, _ = acc.run([0.3, -0.2], *inputs)
    assert last.shape == (2, 1)
    if n == 0:
        assert np.array_equal(last[:, 0], [0.3, -0.2])      # after no sample: s0
    else:
        S_ref, Y_ref = (np.array(v) for v in f.mapaccum(n)([0.3, -0.2], *inputs))
        assert np.array_equal(S, S_ref) and np.array_equal(Y, Y_ref)
        assert np.array_equal(last[:, 0], S_ref[:, -1])
    assert all(m & (m - 1) == 0 and m <= 4 for m in acc._runners)


def test_the_accumulator_takes_only_powers_of_two_and_inputs_of_one_length():
    x, u = ca.SX.sym("s"), ca.SX.sym("u")
    f = ca.Function("f", [x, u], [x + u, x])
    with pytest.raises(ValueError, match="power of two"):
        codegen.Accumulator(f, longest=1000)
    acc = codegen.Accumulator(f)
    with pytest.raises(ValueError, match="one column per sample"):
        acc.run([0.0], np.zeros(5))
    g = ca.Function("g", [x, u, ca.SX.sym("p")], [x + u, x])
    with pytest.raises(ValueError, match="one column per sample"):
        codegen.Accumulator(g).run([0.0], np.zeros((1, 5)), np.zeros((1, 4)))
