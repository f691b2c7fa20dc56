"""What the fast paths change must not change numbers: compile flags, the target
architecture's fallback, the buffered runner's checks, the numpy matrix exponential."""
import casadi as ca
import numpy as np
import pytest
import scipy.linalg

from conftest import variant
from hysteresis_ocp import codegen
from hysteresis_ocp.hem import HEM, KernelParameters, LogNormal, Normal
from hysteresis_ocp.plant import chain
from hysteresis_ocp.plant.structure import expm, structure_state_space


def _kernel_grid_function():
    hem = HEM(KernelParameters(eta=1 / 3.3, M_R=190e3, gamma=6.06e-7, tau=7.2e-9),
              LogNormal(4e3, 0.6), Normal(0, 30e3), 8, 32)
    x, H = ca.MX.sym("x", hem.n), ca.MX.sym("H")
    return hem, ca.Function("flags_check", [x, H], list(hem.update(x, H, 5e-5, active=True)))


@pytest.mark.skipif(not codegen.compiler_available(), reason="needs a C compiler")
def test_the_compile_flags_and_target_change_no_bit(tmp_path, monkeypatch):
    """The grid on its active set (every branch of the kernel) built with -O2 and with the
    flags in use, for the CPU's level and for generic code: bitwise the same."""
    monkeypatch.setenv("HOCP_CACHE", str(tmp_path))
    hem, f = _kernel_grid_function()
    code_dir = tmp_path / "src"
    code_dir.mkdir()
    cg = ca.CodeGenerator("flags_check.c", {"with_header": False})
    cg.add(f)
    cg.generate(str(code_dir) + "/")
    code = (code_dir / "flags_check.c").read_text()
    builds = {"O2": ("-O2", "-fPIC", "-shared"), "generic": codegen.compile_flags(None)}
    if codegen.target_arch():
        builds["arch"] = codegen.compile_flags(codegen.target_arch())
    rng = np.random.default_rng(1)
    X = rng.uniform(0, 1, (hem.n, 60))
    H = np.linspace(-90e3, 90e3, 60)
    out = {}
    for tag, flags in builds.items():
        lib = tmp_path / f"flags_check-{tag}.so"
        assert codegen._build_library(code, lib, flags)
        g = ca.external("flags_check", str(lib))
        out[tag] = [np.concatenate([np.array(v).ravel() for v in g(X[:, j], H[j])])
                    for j in range(60)]
    for tag in out:
        assert all(np.array_equal(a, b) for a, b in zip(out[tag], out["O2"])), tag


def test_a_compiler_that_rejects_the_target_falls_back_to_generic_code(tmp_path, monkeypatch):
    monkeypatch.setenv("HOCP_CACHE", str(tmp_path))
    monkeypatch.setattr(codegen, "target_arch", lambda: "no-such-arch")
    x = ca.SX.sym("x")
    f = ca.Function("fallback_check", [x], [ca.sin(x) * 2])
    g = codegen.compile_function(f)
    if codegen.compiler_available():
        assert not g.is_a("SXFunction")                  # compiled, generic
        assert [p.name.split("-")[1] for p in tmp_path.glob("fallback_check-*.so")] == ["generic"]
    assert float(g(0.5)) == float(f(0.5))


def test_the_runner_checks_the_row_counts_it_writes_through():
    s, u = ca.SX.sym("s", 2), ca.SX.sym("u")
    acc = codegen.Accumulator(ca.Function("f", [s, u], [s + u, s[0]]))
    with pytest.raises(ValueError, match="state of 2 and inputs of \\[1\\] rows, got 3"):
        acc.run([0.0, 0.0, 0.0], np.zeros((1, 4)))
    with pytest.raises(ValueError, match="got 2 and \\[2\\]"):
        acc.run([0.0, 0.0], np.zeros((2, 4)))


@pytest.mark.parametrize("name", ["oty77.yaml", "oty77-rod.yaml", "oty77-rig.yaml"])
@pytest.mark.parametrize("dt", [5e-5, 1e-3])
def test_the_matrix_exponential_matches_scipy(name, dt):
    """The first-order-hold block matrix of each config's structure and sensors (norms
    up to 1e9: states in metres, volts, their rates) against scipy.linalg.expm."""
    cfg = variant(name)
    ss = structure_state_space(cfg).series(chain.sensor_state_space(cfg.rig))
    n = ss.n
    big = np.zeros((n + 2, n + 2))
    big[:n, :n], big[:n, n:n + 1], big[n, n + 1] = ss.A * dt, ss.B * dt, 1.0
    E, ref = expm(big), scipy.linalg.expm(big)
    # scipy's own result moves by as much when the matrix is balanced first: the spread
    # of the problem's conditioning, 1e-13 of the largest entry at the rig's stiffness
    assert np.max(np.abs(E - ref)) <= 2e-12 * np.abs(ref).max()
    rng = np.random.default_rng(3)
    for scale in (1e-3, 1.0, 30.0):
        A = rng.normal(size=(6, 6)) * scale
        assert np.allclose(expm(A), scipy.linalg.expm(A), rtol=1e-12, atol=1e-14 * np.abs(
            scipy.linalg.expm(A)).max())
