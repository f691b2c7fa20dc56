"""Compile CasADi Functions to C once and reuse the shared library.

The model equations stay CasADi expressions; this only changes how they are evaluated:
CasADi generates C for a Function, gcc builds a shared library in a cache folder keyed
by a hash of the generated code, and ``casadi.external`` loads it. The same code on the
same machine is compiled once (seconds), later runs load it in milliseconds. Without a C
compiler the Function is returned as it is and runs in CasADi's virtual machine.
"""
from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import casadi as ca

CC = os.environ.get("HOCP_CC", "gcc")
FLAGS = ("-O2", "-fPIC", "-shared")


def cache_dir() -> Path:
    root = os.environ.get("HOCP_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME", os.path.expanduser("~/.cache")), "hysteresis_ocp")
    return Path(root)


def compiler_available() -> bool:
    return os.environ.get("HOCP_NO_COMPILE", "") == "" and shutil.which(CC) is not None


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
    if not target.exists():
        target.parent.mkdir(parents=True, exist_ok=True)
        src = target.with_suffix(".c")
        src.write_text(code)
        partial = target.with_suffix(f".{os.getpid()}.tmp")
        proc = subprocess.run([CC, *FLAGS, str(src), "-o", str(partial), "-lm"],
                              capture_output=True, text=True)
        if proc.returncode != 0:
            return f   # keep working in the virtual machine; nothing is lost but speed
        os.replace(partial, target)   # atomic: parallel processes never load a partial file
    return ca.external(name, str(target))
