"""Compile CasADi Functions to C once and reuse the shared library; keep derived
Functions (a Jacobian) that take long to build.

The model equations stay CasADi expressions; this only changes how they are evaluated:
CasADi generates C for a Function, gcc builds a shared library in a cache folder keyed
by a hash of the generated code, and ``casadi.external`` loads it. The same code on the
same machine is compiled once (seconds), later runs load it in milliseconds. Without a C
compiler the Function is returned as it is and runs in CasADi's virtual machine.

``Accumulator`` runs a step Function over a horizon of any length from a few mapaccum
runners, built once (building one costs about as much as running it).

``derived`` keeps a Function built from another one (its Jacobian, say) in the same
folder, keyed by a hash of the other's serialization and a name: whatever changes the
source expression (parameters, model code) changes the key; a change of how the derived
Function is built from it needs a new name.
"""
from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import casadi as ca
import numpy as np

from . import cache
from .errors import ConfigError

CC = os.environ.get("HOCP_CC", "gcc")
FLAGS = ("-O2", "-fPIC", "-shared")


def cache_dir() -> Path:
    """The cache folder (``cache.root``: HOCP_CACHE, or a temporary one if unwritable)."""
    return cache.root()


def eval_threads() -> int:
    """Threads for evaluating a Function mapped over independent stages: HOCP_THREADS, or
    the machine's cores. Each stage is computed alone, in the same order of operations,
    so the count changes the time only, never the numbers. ``hocp run`` sets 1 in its
    workers, which already fill the cores."""
    raw = os.environ.get("HOCP_THREADS", "")
    if raw == "":
        return max(1, os.cpu_count() or 1)
    try:
        n = int(raw)
    except ValueError:
        n = 0
    if n < 1:
        raise ConfigError(f"HOCP_THREADS={raw!r}: must be a whole number >= 1")
    return n


def mapped(f: ca.Function, n: int) -> ca.Function:
    """``f`` mapped over ``n`` independent evaluations, on eval_threads() threads."""
    k = min(eval_threads(), n)
    return f.map(n, "thread", k) if k > 1 else f.map(n)


class Accumulator:
    """``f(s, *inputs) -> (s_next, out)`` run over n samples, as ``f.mapaccum(n)`` would:
    ``run(s0, *inputs)`` with each input an array of n columns returns (S, Y), the states
    after every sample (without ``keep_states`` only the last, one column: s0 for n = 0)
    and the outputs.

    Building ``mapaccum(n)`` costs time that grows with n unevenly (for the plant step: 5
    ms up to 512 samples, about 0.08 s from 1000 to 5000, 0.9-1.1 s at 10 000 and 1.1-1.3
    s at 20 000, `python benchmarks/simulation_speed.py --runner-build`; running the
    default plant over 10 000 samples takes 1.2-1.7 s), and a runner per length would
    pay it for every new length. Here a horizon is cut into runs of power-of-two lengths
    up to ``longest`` (10 000 = 19 x 512 + 256 + 16), each runner built once. The steps are the same evaluations in the same order: the numbers
    are bitwise those of one mapaccum(n)."""

    def __init__(self, f: ca.Function, longest: int = 512):
        if longest < 1 or longest & (longest - 1):
            raise ValueError(f"longest: must be a power of two, not {longest}")
        self.f, self.longest = f, longest
        self._runners: dict[int, ca.Function] = {}

    def _runner(self, m: int) -> ca.Function:
        if m not in self._runners:
            self._runners[m] = self.f.mapaccum(m)
        return self._runners[m]

    def run(self, s0, *inputs, keep_states: bool = False):
        inputs = [np.asarray(x, float) for x in inputs]
        n = inputs[0].shape[1] if inputs[0].ndim == 2 else -1
        if n < 0 or any(x.ndim != 2 or x.shape[1] != n for x in inputs):
            raise ValueError("Accumulator.run: every input must be 2-D with one column per "
                             f"sample, got shapes {[x.shape for x in inputs]}")
        s = np.asarray(s0, float).ravel()
        states, outputs, a = [], [], 0
        while a < n:
            m = min(self.longest, 1 << ((n - a).bit_length() - 1))
            S, Y = self._runner(m)(s, *(x[:, a:a + m] for x in inputs))
            S = np.array(S)
            s = S[:, -1]
            outputs.append(np.array(Y))
            if keep_states:
                states.append(S)
            a += m
        Y = np.hstack(outputs) if outputs else np.zeros((self.f.size1_out(1), 0))
        if not keep_states:
            return s.reshape(-1, 1), Y        # for n = 0, s0
        return (np.hstack(states) if states else np.zeros((s.size, 0))), Y


def compiler_available() -> bool:
    return os.environ.get("HOCP_NO_COMPILE", "") == "" and shutil.which(CC) is not None


_DERIVED: dict[str, ca.Function] = {}


def derived(name: str, source: ca.Function, build) -> ca.Function:
    """``build()``, a Function that depends only on ``source``: built once per source and
    machine, then loaded from the cache (and kept in memory for this process)."""
    digest = hashlib.sha256((source.serialize() + name + ca.__version__).encode()).hexdigest()[:16]
    key = f"{name}-{digest}"
    if key in _DERIVED:
        return _DERIVED[key]
    target = cache_dir() / f"{key}.casadi"
    f = _load_verified(target)
    if f is None:
        f = build()
        try:
            target.parent.mkdir(parents=True, exist_ok=True)
            partial = cache.partial(target)
            f.save(str(partial))
            cache.install(partial, target)   # atomic and sealed, as the compiled libraries
        except (OSError, RuntimeError):
            pass                          # an unwritable cache costs time, not results
    if len(_DERIVED) >= 8:                # a sweep over many models: keep the latest
        _DERIVED.pop(next(iter(_DERIVED)))
    _DERIVED[key] = f
    return f


def compile_function(f: ca.Function) -> ca.Function:
    """``f`` evaluated from a compiled shared library (or ``f`` itself without a compiler)."""
    if not compiler_available():
        return f
    name = f.name()
    with tempfile.TemporaryDirectory() as tmp:
        cg = ca.CodeGenerator(f"{name}.c", {"with_header": False})
        cg.add(f)
        cg.generate(tmp + os.sep)
        code = (Path(tmp) / f"{name}.c").read_text()
    digest = hashlib.sha256((code + " ".join(FLAGS) + ca.__version__).encode()).hexdigest()[:16]
    target = cache_dir() / f"{name}-{digest}.so"
    # never load a library that is not the one built: a truncated one kills the process
    # (SIGBUS), an empty one fails to open; missing, damaged or unsealed, it is built again
    if not cache.verified(target) and not _build_library(code, target):
        return f   # keep working in the virtual machine; nothing is lost but speed
    return ca.external(name, str(target))


def _build_library(code: str, target: Path) -> bool:
    """Compile ``code`` to the shared library ``target``, atomically (parallel processes
    never load a partial file) and sealed (``cache.install``); False if that fails."""
    src, partial = cache.partial(target.with_suffix(".c")), cache.partial(target)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        src.write_text(code)
        proc = subprocess.run([CC, *FLAGS, str(src), "-o", str(partial), "-lm"],
                              capture_output=True, text=True)
        if proc.returncode != 0:
            return False
        cache.install(partial, target)
        os.replace(src, target.with_suffix(".c"))   # kept beside it, to read
        return True
    except OSError:
        return False
    finally:
        for leftover in (src, partial):
            leftover.unlink(missing_ok=True)


def _load_verified(target: Path) -> ca.Function | None:
    """The derived Function saved at ``target``, if it matches its seal and this casadi
    reads it; else None (it is built again)."""
    if not cache.verified(target):
        return None
    try:
        return ca.Function.load(str(target))
    except RuntimeError:          # a file from another casadi build
        return None
