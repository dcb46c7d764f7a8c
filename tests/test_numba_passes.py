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
                                        "abi_sizes": True, "list_vars": True, "stmt_lists": True,
                                        "use_defs": True}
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


@pytest.fixture
def numbas_own_lists(monkeypatch):
    """A function giving numba's own ``list_vars`` of an instruction (the patches undone)."""
    from numba.core import ir

    stmt_list_vars, expr_list_vars = _numba_passes.ORIGINAL["stmt_lists"]

    def own(inst):
        with monkeypatch.context() as m:
            m.setattr(ir.Inst, "_rec_list_vars", _numba_passes.ORIGINAL["list_vars"])
            m.setattr(ir.Stmt, "list_vars", stmt_list_vars)
            m.setattr(ir.Expr, "list_vars", expr_list_vars)
            return inst.list_vars()

    return own


def _instructions(blocks):
    from numba.core import ir

    for block in blocks.values():
        for stmt in block.body:
            yield stmt
            value = getattr(stmt, "value", None)
            if isinstance(value, ir.Inst):
                yield value


@pytest.mark.parametrize("which", range(4))
def test_statement_lists_in_one_frame_give_numbas_own_lists(which, numbas_own_lists):
    # the same Var objects in the same order, for every statement and expression
    func_ir = compiler.run_frontend(_kernels()[which])
    checked = 0
    for inst in _instructions(func_ir.blocks):
        want = numbas_own_lists(inst)
        got = inst.list_vars()
        assert len(got) == len(want) and all(a is b for a, b in zip(got, want, strict=True))
        checked += bool(want)
    assert checked > 100  # the comparison covers a real kernel's variables


def _use_defs_as_lists(usedefs):
    # the sets as lists: their iteration order is compared too
    return ({k: list(v) for k, v in usedefs.usemap.items()},
            {k: list(v) for k, v in usedefs.defmap.items()})


@pytest.mark.parametrize("which", range(4))
def test_use_defs_give_numbas_own_maps(which, monkeypatch):
    from numba.core import ir

    func_ir = compiler.run_frontend(_kernels()[which])
    blocks = func_ir.blocks
    # an assignment of another shape (an extra attribute holding a variable) takes numba's steps
    some = next(s for s in _instructions(blocks) if isinstance(s, ir.Assign)
                and isinstance(s.value, ir.Expr))
    some.extra = some.target.scope.redefine("extra", some.loc)
    got = _use_defs_as_lists(analysis.compute_use_defs(blocks))
    with monkeypatch.context() as m:
        m.setattr(ir.Inst, "_rec_list_vars", _numba_passes.ORIGINAL["list_vars"])
        m.setattr(ir.Stmt, "list_vars", _numba_passes.ORIGINAL["stmt_lists"][0])
        m.setattr(ir.Expr, "list_vars", _numba_passes.ORIGINAL["stmt_lists"][1])
        want = _use_defs_as_lists(_numba_passes.ORIGINAL["use_defs"](blocks))
    assert got == want
    assert any(some.extra.name in uses for uses in want[0].values())
    assert sum(map(len, want[0].values())) > 10 and sum(map(len, want[1].values())) > 10


# a kernel with lane loops (network.master_step inlines a dozen kernels), compiled in a
# child process whose numba is patched or left as it is: its LLVM IR text is printed
_LLVM_SCRIPT = """
import numba
import bilateral
from bilateral.worlds import network
kernel = network.master_step
@numba.njit
def wrapper(p, s, lanes, gain):
    kernel(p, s, lanes, gain)
sig = (numba.float64[:, :], numba.float64[:, :], numba.int64, numba.float64)
wrapper.compile(sig)
print(wrapper.inspect_llvm(sig))
"""


def test_the_patched_compile_gives_numbas_own_llvm_ir():
    # this round's patches (statement lists, use-def maps) against numba's own code: the same
    # LLVM text, character for character (in one process the second compile's names differ by
    # numba's global counters, so two processes; the earlier patches stay on in both, as
    # every preset's golden digest checks them, and numba's SSA would double this test's time)
    import os
    import subprocess
    import sys
    import tempfile

    runs = []
    with tempfile.TemporaryDirectory() as cache:
        for as_is in ("", "stmt_lists,use_defs"):
            own = os.path.join(cache, as_is or "patched")
            env = {**os.environ, "BILATERAL_NUMBA_AS_IS": as_is, "NUMBA_CACHE_DIR": own,
                   "BILATERAL_CACHE_DIR": own}
            runs.append(subprocess.Popen([sys.executable, "-c", _LLVM_SCRIPT], env=env,
                                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True))
        patched, as_numba = [run.communicate(timeout=600) for run in runs]
    assert all(run.returncode == 0 for run in runs), patched[1][-2000:] + as_numba[1][-2000:]
    assert patched[0].count("\n") > 500  # a real loop's module
    assert patched[0] == as_numba[0]
