"""A damaged cache costs a rebuild, never a crash or another result: every artifact
(compiled model .so, derived .casadi Function, protocol state .npz) is checked against the
seal written with it before it is used; an unwritable cache folder is replaced by a
temporary one, with one warning line."""
import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest

from conftest import CONFIGS
from hysteresis_ocp import cache
from helpers import HOCP

KINDS = ("*.so", "*.casadi", "protocol/*.npz")


def _config(folder: Path) -> Path:
    f = folder / "q.yaml"                  # small, with a (short) magnetization protocol
    f.write_text(f"extends: {CONFIGS / 'oty77.yaml'}\nname: q\n"
                 "material: {grid: {n_coercive: 2, n_interaction: 8}}\n"
                 "protocol: {magnetization: {frequency_Hz: 100.0, amplitude_V: 1.0, cycles: 0.5}}\n"
                 "numerics: {substeps: 1}\n")
    return f


def _solve(config: Path, out: Path, cache_folder) -> subprocess.CompletedProcess:
    """hocp solve on the small config: it uses every kind of artifact."""
    env = {**os.environ, "HOCP_CACHE": str(cache_folder)}
    return subprocess.run([*HOCP, "solve", "--config", str(config), "--freq", "1000",
                           "--periods", "1", "--amplitude", "10", "--out", str(out), "--quiet"],
                          capture_output=True, text=True, env=env, timeout=300)


@pytest.fixture(scope="module")
def warm(tmp_path_factory):
    """An undamaged cache and the solve it gives: (config, cache folder, control.csv)."""
    d = tmp_path_factory.mktemp("warm")
    config = _config(d)
    proc = _solve(config, d / "ref", d / "cache")
    assert proc.returncode == 0, proc.stderr
    for kind in KINDS:                    # each kind is there, sealed, to be damaged
        found = list((d / "cache").glob(kind))
        assert found and all(cache.verified(f) for f in found), kind
    return config, d / "cache", (d / "ref/control.csv").read_bytes()


DAMAGE = {
    "truncated": lambda data: data[:len(data) // 2],     # a .so so cut gave SIGBUS
    "empty": lambda data: b"",
    "garbage": lambda data: os.urandom(len(data)),        # same size, other bytes
}


@pytest.mark.parametrize("how", DAMAGE)
def test_damaged_artifacts_are_rebuilt_and_give_the_same_result(warm, tmp_path, how):
    config, good, expected = warm
    folder = tmp_path / "cache"
    shutil.copytree(good, folder)
    damaged = [f for kind in KINDS for f in folder.glob(kind)]
    for f in damaged:
        f.write_bytes(DAMAGE[how](f.read_bytes()))
        assert not cache.verified(f)
    proc = _solve(config, tmp_path / "out", folder)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""
    assert (tmp_path / "out/control.csv").read_bytes() == expected
    assert all(cache.verified(f) for f in damaged)          # repaired in place


def test_an_unsealed_cache_is_rebuilt_once(warm, tmp_path):
    """Files without their seal (an older version's cache, or a seal lost) are not
    trusted: built again and sealed; the next run loads them."""
    config, good, expected = warm
    folder = tmp_path / "cache"
    shutil.copytree(good, folder)
    for seal in folder.rglob("*" + cache.SEAL):
        seal.unlink()
    assert _solve(config, tmp_path / "a", folder).returncode == 0
    assert all(cache.verified(f) for kind in KINDS for f in folder.glob(kind))
    stamps = {f: f.stat().st_mtime_ns for kind in KINDS for f in folder.glob(kind)}
    assert _solve(config, tmp_path / "b", folder).returncode == 0
    assert {f: f.stat().st_mtime_ns for f in stamps} == stamps       # loaded, not rebuilt
    for out in ("a", "b"):
        assert (tmp_path / out / "control.csv").read_bytes() == expected


def _assert_fallback(proc, wanted: Path):
    assert proc.returncode == 0, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "warning" in lines[0] and str(wanted) in lines[0], proc.stderr
    tmp = Path(re.search(r"using (\S+) for this run", lines[0]).group(1))
    assert not tmp.exists()                  # the stand-in is removed at exit


def test_a_cache_path_that_cannot_be_created_falls_back_to_a_temporary_folder(warm, tmp_path):
    config, _, expected = warm
    (tmp_path / "file").write_text("not a folder")
    wanted = tmp_path / "file" / "cache"
    _assert_fallback(_solve(config, tmp_path / "out", wanted), wanted)
    assert (tmp_path / "out/control.csv").read_bytes() == expected


def test_a_read_only_cache_folder_falls_back_to_a_temporary_folder(warm, tmp_path):
    config, good, expected = warm
    folder = tmp_path / "cache"
    shutil.copytree(good, folder)
    for f in folder.rglob("*" + cache.SEAL):    # what it holds must not be trusted
        f.write_text("0 0\n")
    for d in (folder / "protocol", folder):
        d.chmod(0o555)
    try:
        if os.access(folder, os.W_OK):
            pytest.skip("this user writes into read-only folders (root)")
        _assert_fallback(_solve(config, tmp_path / "out", folder), folder)
        assert (tmp_path / "out/control.csv").read_bytes() == expected
    finally:
        for d in (folder, folder / "protocol"):
            d.chmod(0o755)


@pytest.mark.slow
def test_a_sweep_on_an_unwritable_cache_warns_once_for_all_its_workers(tmp_path):
    """hocp run chooses the stand-in folder before it starts its workers: one warning,
    one temporary folder, the workers share it."""
    from test_sweep import experiment
    exp = experiment(tmp_path, cases="[{frequency_Hz: 500}, {frequency_Hz: 1000}]")
    (tmp_path / "file").write_text("not a folder")
    wanted = tmp_path / "file" / "cache"
    proc = subprocess.run([*HOCP, "run", str(exp), "--out", str(tmp_path / "res"), "--quiet",
                           "--jobs", "2"], capture_output=True, text=True, timeout=300,
                          env={**os.environ, "HOCP_CACHE": str(wanted)})
    _assert_fallback(proc, wanted)
