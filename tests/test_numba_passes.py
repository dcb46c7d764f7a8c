"""The compile-time patches of numba's analyses (bilateral._numba_passes) change nothing.

Each patched analysis is run beside numba's own on the IR of real sample-loop kernels
(several loops over lanes, branches, variables assigned many times): the same live
sets, the same SSA form (statement for statement, fresh names and phi nodes included).
The compiled results themselves are checked bit for bit by tests/test_golden.py.
"""

from __future__ import annotations

import copy
import io

import pytest
from numba.core import analysis, compiler, ssa

import bilateral  # noqa: F401  (installs the patches)
from bilateral import _numba_passes
from bilateral.controllers import environment_estimation
from bilateral.worlds import network


def _kernels():
    # kernels with several lane loops and reassigned locals (SSA violators), and branches
    return [network.master_step.py_func, network.slave_step.py_func, network._head.py_func,
            environment_estimation.environment_estimate_update.py_func]


def _dump(blocks) -> str:
    out = io.StringIO()
    for label in blocks:
        out.write(f"label {label}:\n")
        for stmt in blocks[label].body:
            out.write(f"    {stmt}\n")
    return out.getvalue()


def test_the_patches_are_applied_to_this_numba():
    # if a numba release changes these functions, the patches are skipped and this says so
    # (compiles are then only slower)
    assert _numba_passes.INSTALLED == {"ssa": True, "liveness": True, "call_types": True,
                                        "abi_sizes": True, "list_vars": True}
    assert _numba_passes.install() == _numba_passes.INSTALLED  # idempotent


@pytest.mark.parametrize("which", range(4))
def test_ssa_with_an_index_gives_numbas_own_ssa(which):
    func_ir = compiler.run_frontend(_kernels()[which])
    ours = copy.deepcopy(func_ir.blocks)
    theirs = copy.deepcopy(func_ir.blocks)
    violators = ssa._find_defs_violators(theirs, analysis.compute_cfg_from_blocks(theirs))
    assert len(violators) >= 2  # the comparison means something: variables to fix
    # numba's fresh names come from the scope: both runs start from copies of one scope
    scope_ours, scope_theirs = next(iter(ours.values())).scope, next(iter(theirs.values())).scope
    assert scope_ours is not scope_theirs
    got = _dump(ssa._run_ssa(ours))
    want = _dump(_numba_passes.ORIGINAL["ssa"](theirs))
    assert got == want
    assert "phi" in want


@pytest.mark.parametrize("which", range(4))
def test_bitset_liveness_gives_numbas_own_live_map(which):
    func_ir = compiler.run_frontend(_kernels()[which])
    blocks = func_ir.blocks
    cfg = analysis.compute_cfg_from_blocks(blocks)
    usedefs = analysis.compute_use_defs(blocks)
    got = _numba_passes.bitset_live_map(cfg, blocks, usedefs.usemap, usedefs.defmap)
    want = _numba_passes.ORIGINAL["liveness"](cfg, blocks, usedefs.usemap, usedefs.defmap)
    assert got == want
    assert sum(len(v) for v in want.values()) > 10


def test_the_call_type_memo_answers_as_numba_does():
    import numba
    from numba.core import types

    context = numba.core.registry.cpu_target.typing_context
    context.refresh()
    add = context.resolve_value_type(__import__("operator").add)
    args = (types.float64, types.float64)
    first = add.get_call_type(context, args, {})
    again = add.get_call_type(context, args, {})
    assert again is first
    assert first == _numba_passes.ORIGINAL["call_types"](add, context, args, {})
    # a failure is not remembered: it raises each time
    with pytest.raises(numba.core.errors.TypingError):
        add.get_call_type(context, (types.float64, types.unicode_type), {})
    with pytest.raises(numba.core.errors.TypingError):
        add.get_call_type(context, (types.float64, types.unicode_type), {})


@pytest.mark.parametrize("which", range(4))
def test_list_vars_in_line_gives_numbas_own_lists(which):
    # every statement of a real kernel's IR, and every expression inside one
    from numba.core import ir

    func_ir = compiler.run_frontend(_kernels()[which])
    original = _numba_passes.ORIGINAL["list_vars"]
    checked = 0
    for block in func_ir.blocks.values():
        for stmt in block.body:
            value = getattr(stmt, "value", None)
            values = [stmt, value] if isinstance(value, ir.Inst) else [stmt]
            for inst in values:
                want = original(inst, inst._kws if isinstance(inst, ir.Expr) else inst.__dict__)
                got = inst.list_vars()
                assert [v.name for v in got] == [v.name for v in want]
                assert all(a is b for a, b in zip(got, want, strict=True))
                checked += 1
    assert checked > 100  # the comparison covers a real kernel
