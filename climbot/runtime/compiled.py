"""Compiled forms of model Functions: C code generation with gcc, cached on disk.

`compile_function(f)` generates C for a CasADi Function, compiles it once
into a shared library keyed by a hash of the Function's serialised
expression (plus compiler flags and CasADi version), and loads it with
`casadi.external`.  A second call, in this process or a later one, loads the
cached library without compiling.  Writes are atomic, so concurrent workers
never load a half-written library.

`BufferCall` wraps casadi's FunctionBuffer: inputs and outputs are numpy
arrays bound once, so a call costs no numpy-to-DM conversion.

Compile only model Functions this way, never a whole expanded NLP (that is
hundreds of MB of C and minutes of gcc).
"""

from __future__ import annotations

import os
import platform
import shutil
import subprocess
from pathlib import Path

import casadi as ca
import numpy as np

from climbot.runtime.store import content_key, sweep_stale, temp_folder

DEFAULT_FLAGS = ("-O3", "-march=native", "-fPIC", "-shared")


def cache_dir() -> Path:
    """Where compiled libraries live: $CLIMBOT_CACHE, else ~/.cache/climbot."""
    root = os.environ.get("CLIMBOT_CACHE") or os.path.join(
        os.path.expanduser("~"), ".cache", "climbot")
    return Path(root)


def _key(f: ca.Function, flags: tuple[str, ...], compiler: str) -> str:
    return content_key(f.serialize(), " ".join((compiler, *flags, ca.__version__,
                                                platform.machine())), length=20)


def compile_function(f: ca.Function, *, flags: tuple[str, ...] = DEFAULT_FLAGS,
                     compiler: str | None = None, directory: Path | None = None) -> ca.Function:
    """A compiled, disk-cached equivalent of `f` (same name, inputs and outputs).

    Raises:
        RuntimeError: no C compiler was found, or it failed (its output is quoted).
    """
    compiler = compiler or os.environ.get("CC") or "gcc"
    if shutil.which(compiler) is None:
        raise RuntimeError(f"no C compiler {compiler!r} on PATH; set CC or install gcc")
    directory = Path(directory) if directory is not None else cache_dir()
    directory.mkdir(parents=True, exist_ok=True)
    library = directory / f"{f.name()}_{_key(f, flags, compiler)}.so"
    if not library.exists():
        sweep_stale(directory)
        with temp_folder(directory, f.name()) as tmp:
            source = f"{f.name()}.c"
            generator = ca.CodeGenerator(source, {"with_header": False})
            generator.add(f)
            generator.generate(tmp + os.sep)
            target = Path(tmp) / library.name
            proc = subprocess.run([compiler, *flags, source, "-o", str(target), "-lm"],
                                  cwd=tmp, capture_output=True, text=True)
            if proc.returncode != 0:
                raise RuntimeError(f"compiling {f.name()} failed:\n{proc.stderr[-2000:]}")
            os.replace(target, library)
    return ca.external(f.name(), str(library))


class BufferCall:
    """Low-overhead evaluation of a Function on fixed numpy buffers.

    Example:
        call = BufferCall(fn)
        call.inputs[0][:] = q      # write inputs in place
        call()                     # evaluate
        u = call.outputs[0]        # read outputs (views, overwritten each call)

    All inputs and outputs must be dense.
    """

    def __init__(self, f: ca.Function):
        self.function = f
        self.inputs = [np.zeros(f.size_in(i), order="F") for i in range(f.n_in())]
        self.outputs = [np.zeros(f.size_out(i), order="F") for i in range(f.n_out())]
        for i in range(f.n_in()):
            if f.nnz_in(i) != self.inputs[i].size:
                raise ValueError(f"{f.name()}: input {f.name_in(i)} is sparse")
        for i in range(f.n_out()):
            if f.nnz_out(i) != self.outputs[i].size:
                self.outputs[i] = np.zeros(f.nnz_out(i))
        self._buffer, self._trigger = f.buffer()
        for i, arr in enumerate(self.inputs):
            self._buffer.set_arg(i, memoryview(arr.reshape(-1, order="F")))
        for i, arr in enumerate(self.outputs):
            self._buffer.set_res(i, memoryview(arr.reshape(-1, order="F")))

    def __call__(self) -> list[np.ndarray]:
        self._trigger()
        return self.outputs
