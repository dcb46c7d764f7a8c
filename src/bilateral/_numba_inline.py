"""Faster cold compiles: numba's IR inliner copies a callee's blocks with one shared memo.

Every kernel of a sample loop is inlined at numba's IR level (``inline="always"``),
because numba does not inline a kernel passed as an argument and the loops must
vectorise. To inline, ``numba.core.inline_closurecall.InlineWorker.inline_ir``
deep-copies the callee's IR block by block, each block with a fresh memo. All
blocks of a function share one ``Scope`` holding every variable, so each block's
copy copies the whole scope again: the cost grows with blocks x variables, and
for the network world it was about 90 % of a cold compile (cProfile of
``bilateral.simulate`` in an empty cache: 37 of 40 s in ``copy_ir``).

This module gives those block copies of one ``inline_ir`` call one shared memo, so
the scope (and every other shared object) is copied once, as ``copy.deepcopy``
of the whole block dictionary would. The IR that results has the same
statements; the compiled code and every result are unchanged (``tests/test_golden.py``
checks every preset bit for bit). Measured on the 2-core machine: the network
world's single-run compile 18.9 s -> 10.5 s.

The patch is applied only if numba's inliner has the shape it was written for;
otherwise numba is left as it is (compiles are then only slower).
"""

from __future__ import annotations

import contextvars
import copy

_MEMO: contextvars.ContextVar[dict | None] = contextvars.ContextVar("bilateral_inline_memo",
                                                                     default=None)


class _SharedMemoCopy:
    """Stand-in for the ``copy`` module inside numba's inliner (it uses only ``deepcopy``).

    Blocks of one function (one ``Scope``) share a memo; the inliner's second copy
    (of its first copy, whose blocks have the copied scope) gets a memo of its own.
    """

    @staticmethod
    def deepcopy(obj, memo=None):
        memos = _MEMO.get()
        scope = getattr(obj, "scope", None)
        if memo is not None or memos is None or scope is None:
            return copy.deepcopy(obj, memo)
        return copy.deepcopy(obj, memos.setdefault(id(scope), {}))


def install() -> bool:
    """Patch numba's inliner once; returns whether it is patched."""
    try:
        from numba.core import inline_closurecall as icc
    except ImportError:  # pragma: no cover - numba is a dependency
        return False
    worker = getattr(icc, "InlineWorker", None)
    original = getattr(worker, "inline_ir", None)
    if original is None or getattr(icc, "copy", None) is not copy:
        return getattr(original, "_bilateral_shared_memo", False)

    def inline_ir(self, *args, **kwargs):
        # the memos live for one inlining only (keyed by scope identity, which is reused)
        token = _MEMO.set({})
        try:
            return original(self, *args, **kwargs)
        finally:
            _MEMO.reset(token)

    inline_ir._bilateral_shared_memo = True
    icc.copy = _SharedMemoCopy()
    worker.inline_ir = inline_ir
    return True


INSTALLED = install()
