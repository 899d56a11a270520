"""Make Dr.Jit find a usable LLVM before mitsuba / sionna are imported.

Dr.Jit's CPU backend needs libLLVM >= 15, and LLVM 15 aborts at the first kernel on these machines
(DESIGN.md), so CTMap looks for libLLVM 19 (then 18, 17, 16) and sets ``DRJIT_LIBLLVM_PATH`` when the
user has not set it. ``require_llvm()`` raises :class:`MissingDependency` with the install command when
none is found (and there is no CUDA GPU, which Dr.Jit would use instead).
"""

from __future__ import annotations

import glob
import os

from .errors import MissingDependency

_CANDIDATES = [
    "/usr/lib/x86_64-linux-gnu/libLLVM-{v}.so",
    "/usr/lib/aarch64-linux-gnu/libLLVM-{v}.so",
    "/usr/lib/llvm-{v}/lib/libLLVM-{v}.so",
    "/usr/lib/llvm-{v}/lib/libLLVM.so",
    "/usr/lib/x86_64-linux-gnu/libLLVM-{v}.so.1",
    "/usr/lib/x86_64-linux-gnu/libLLVM.so.{v}.1",
]


def find_llvm() -> str | None:
    """Return the path of a usable libLLVM (19 preferred, never 15 or older), or None."""
    for v in (19, 18, 17, 16):
        for pattern in _CANDIDATES:
            for path in glob.glob(pattern.format(v=v)):
                if os.path.exists(path):
                    return path
    return None


def _has_cuda() -> bool:
    return any(os.path.exists(p) for p in ("/dev/nvidia0", "/dev/nvidiactl"))


def configure_llvm() -> str | None:
    """Set DRJIT_LIBLLVM_PATH unless the user did; return the path in use (or None)."""
    if os.environ.get("DRJIT_LIBLLVM_PATH"):
        return os.environ["DRJIT_LIBLLVM_PATH"]
    path = find_llvm()
    if path:
        os.environ["DRJIT_LIBLLVM_PATH"] = path
    return path


def require_llvm() -> str | None:
    """Like configure_llvm, but raise MissingDependency when neither LLVM >= 16 nor a GPU exists."""
    path = configure_llvm()
    if path is None and not _has_cuda():
        raise MissingDependency(
            "no usable libLLVM found for Dr.Jit's CPU backend (Sionna RT needs LLVM >= 16; LLVM 15 "
            "crashes). Install it with 'apt-get update && apt-get install -y libllvm19' (as root), or "
            "set DRJIT_LIBLLVM_PATH to a libLLVM-19.so."
        )
    return path


configure_llvm()
