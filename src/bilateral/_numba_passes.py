"""Faster cold compiles: numba's front end does the same work with less repetition.

The sample loops inline every kernel into one function per compiled path, so the
IR numba analyses is large (the network world's chunk: thousands of blocks, tens of
thousands of variables), and four parts of numba's front end repeat work over it
(cProfile of ``bilateral.simulate`` of ``delay-step`` in an empty cache, numba 0.68),
and a fifth helper is called far more often than it needs to be:

* **SSA reconstruction** (``numba.core.ssa._run_ssa``) fixes one variable at a time
  (every variable assigned more than once, e.g. each ``for i in range(lanes)`` of a
  kernel) and, for each, runs two rewrite passes over *every* statement of *every*
  block, calling a Python handler per statement: 2 million handler calls, about a
  fifth of the compile. A block that does not mention the variable comes out of those
  passes with the same statements, so here each variable's passes visit only the
  blocks that mention it (an index built once) and carry every other block over as it
  is; a phi node such a block needs is prepended to it afterwards, as numba does.
* **Liveness** (``numba.core.analysis.compute_live_map``) runs after every pass that
  changes the IR; its fix point unions Python sets of variable names along every
  edge, and the sets reaching the end of a long loop body hold nearly every
  variable. Here the same fix points run on Python integers used as bit sets (one
  bit per variable), which union in C, and the result is turned back into the same
  sets of names.
* **Call typing** (``BaseFunction.get_call_type``) tries every template of a function
  at every call site (an arithmetic operator has dozens, and each failure builds an
  error object); the first answer per typing context and argument types is kept.
* **ABI sizes** (``BaseContext.get_abi_sizeof``): LLVM parses the type's text at every
  array access lowered; the size is kept per type.
* **Variables of a statement** (``Inst._rec_list_vars``, behind every ``list_vars``):
  it calls itself for every value of a statement (names, locations, constants) only to
  return nothing for most; leaves are skipped in line (:func:`_fast_rec_list_vars`).
* **Statement lists in one frame** and **use-def maps** (:mod:`bilateral._numba_usedefs`):
  ``Stmt.list_vars`` and ``Expr.list_vars`` walk a statement in one call with the kind of
  each value decided once per Python type, and ``compute_use_defs`` lists an assignment's
  value once instead of twice (``BILATERAL_NUMBA_AS_IS`` names ``stmt_lists``, ``use_defs``).
  Both against neither (``bench/numba_passes_ab.py``, fresh processes and caches, alternated):
  27.1 / 18.1 / 20.9 million Python calls down to 23.9 / 16.2 / 18.7 million for the arm's
  3-joint single run and the network (``delay-step``) and teleop (``compare-wall``) worlds'
  batches of 8; best CPU 9.5 / 7.7 / 9.0 s down to 8.9 / 7.3 / 8.4 s at load 1-1.5.

Measured (CPU time of the first ``simulate`` of ``delay-step`` in an empty cache, the
patched and unpatched runs alternated on the same loaded machine): 11.5 and 14.2 s
against 26.9 and 25.3 s; Python function calls of that compile (cProfile, a count that
does not move with the load) 52.9 million before, 28.4 million after.

All give the same IR as numba's own code: the same statements in the same order,
the same fresh variable names (they are made in the same order), the same phi
nodes, the same live sets; so the compiled code and every result are unchanged
(``tests/test_golden.py`` checks every preset bit for bit, ``bench/simd_report.py``
the packed instructions; ``tests/test_numba_passes.py`` compares both analyses
with numba's own on real loops). A patch is applied only where numba's functions
have the shape it was written for; otherwise numba is left as it is.
"""

from __future__ import annotations

from collections import defaultdict


def _ssa_with_index(ssa, ir, errors, compute_cfg_from_blocks):
    """A ``_run_ssa`` whose per-variable passes visit only the blocks that mention it.

    Numba's ``_run_ssa``, ``_fresh_vars`` and ``_fix_ssa_vars`` with the same handlers,
    in the same order over the blocks, so fresh names and phi nodes come out the same.
    """

    def rewrite(blocks, states, handler, labels):
        # numba's _run_block_rewrite, the blocks outside ``labels`` carried over unvisited
        newblocks = dict(blocks)
        for label in labels:
            blk = blocks[label]
            newblk = ir.Block(scope=blk.scope, loc=blk.loc)
            states["label"] = label
            states["block"] = blk
            newblk.body = list(ssa._run_ssa_block_pass(states, blk, handler))
            newblocks[label] = newblk
        return newblocks

    def run_ssa(blocks):
        if not blocks:
            return {}
        cfg = compute_cfg_from_blocks(blocks)
        df_plus = ssa._iterated_domfronts(cfg)
        violators = ssa._find_defs_violators(blocks, cfg)
        cache_list_vars = ssa._CacheListVars()
        # the blocks that mention each violator (as a target or a use); fixing one violator
        # renames only its own occurrences, so the index stays valid for the others
        # (in the blocks' order: fresh names are made in the order the blocks are visited)
        mentions = defaultdict(list)
        wanted = set(violators)
        for label, blk in blocks.items():
            for stmt in blk.body:
                for var in cache_list_vars.get(stmt):
                    if var.name in wanted:
                        seen = mentions[var.name]
                        if not seen or seen[-1] != label:
                            seen.append(label)
        for varname in violators:
            labels = mentions[varname]
            states = ssa._make_states(blocks)
            states["varname"] = varname
            states["defmap"] = defmap = defaultdict(list)
            blocks = rewrite(blocks, states, ssa._FreshVarHandler(), labels)
            states = ssa._make_states(blocks)
            states["varname"] = varname
            states["defmap"] = defmap
            states["phimap"] = phimap = defaultdict(list)
            states["cfg"] = cfg
            states["phi_locations"] = ssa._compute_phi_locations(df_plus, defmap)
            blocks = rewrite(blocks, states, ssa._FixSSAVars(cache_list_vars), labels)
            for label, philist in phimap.items():
                curblk = blocks[label]
                curblk.body = philist + curblk.body
        if compute_cfg_from_blocks(blocks) != cfg:
            raise errors.CompilerError("CFG mutated in SSA pass")
        return blocks

    return run_ssa


def bitset_live_map(cfg, blocks, var_use_map, var_def_map):
    """``numba.core.analysis.compute_live_map`` on integers as bit sets (same result).

    The variables alive at the entry of each block: the definitions reaching a block
    (forward fix point), then the uses pushed backwards to the predecessors where they
    are reachable and not defined (backward fix point). Both are monotone, so their
    least fixed points do not depend on the order of the updates.
    """
    topo_order = cfg.topo_order()
    bit: dict[str, int] = {}
    names: list[str] = []

    def encode(varset) -> int:
        mask = 0
        for name in varset:
            b = bit.get(name)
            if b is None:
                b = bit[name] = len(names)
                names.append(name)
            mask |= 1 << b
        return mask

    labels = list(blocks.keys())
    use = {label: encode(var_use_map[label]) for label in labels}
    define = {label: encode(var_def_map[label]) for label in labels}
    successors = {label: [out for out, _ in cfg.successors(label)] for label in topo_order}
    predecessors = {label: [inc for inc, _ in cfg.predecessors(label)] for label in topo_order}

    reach: dict = defaultdict(int)
    changed = True
    while changed:
        changed = False
        for label in topo_order:
            new = reach[label] | define.get(label, 0) | use.get(label, 0)
            if new != reach[label]:
                reach[label] = new
                changed = True
            for out in successors[label]:
                merged = reach[out] | new
                if merged != reach[out]:
                    reach[out] = merged
                    changed = True

    live = {label: use[label] for label in labels}
    changed = True
    while changed:
        changed = False
        for label in reversed(topo_order):
            live_here = live.get(label, 0)
            for inc in predecessors[label]:
                merged = live[inc] | ((live_here & reach[inc]) & ~define[inc])
                if merged != live[inc]:
                    live[inc] = merged
                    changed = True

    def decode(mask: int) -> set:
        out = set()
        while mask:
            low = mask & -mask
            out.add(names[low.bit_length() - 1])
            mask ^= low
        return out

    return {label: decode(mask) for label, mask in live.items()}


def _memoised_call_type(original):
    """``BaseFunction.get_call_type`` that remembers each resolved signature.

    Numba types a call by trying the function's templates in turn (an arithmetic operator
    has dozens: scalars, arrays, datetimes, ...; each failure is recorded as an error
    object) at every call site, and an inlined chunk has thousands of sites with the same
    argument types. A template's answer is a function of the typing context and the
    argument types only (its own caches already assume so), so the first answer per
    ``(context, args, kws)`` is kept on the function type; a failure is not kept (it is
    raised again, as numba would).
    """

    def get_call_type(self, context, args, kws):
        memo = self.__dict__.get("_bilateral_call_types")
        if memo is None:
            memo = self.__dict__["_bilateral_call_types"] = {}
        try:
            key = (id(context), tuple(args), tuple(sorted(kws.items())))
            hash(key)
        except TypeError:
            return original(self, context, args, kws)
        sig = memo.get(key)
        if sig is None:
            sig = original(self, context, args, kws)
            if sig is not None:
                memo[key] = sig
        return sig

    get_call_type._bilateral = True
    return get_call_type


def _memoised_abi_sizeof(original):
    """``BaseContext.get_abi_sizeof`` remembered per LLVM type (LLVM parses the type each time)."""

    def get_abi_sizeof(self, ty):
        memo = self.__dict__.get("_bilateral_abi_sizes")
        if memo is None:
            memo = self.__dict__["_bilateral_abi_sizes"] = {}
        key = str(ty)
        size = memo.get(key)
        if size is None:
            size = memo[key] = original(self, ty)
        return size

    get_abi_sizeof._bilateral = True
    return get_abi_sizeof


# numba's own functions, as they were before :func:`install` (for the tests' comparisons)
ORIGINAL: dict = {}


def _fast_rec_list_vars(ir):
    """``Inst._rec_list_vars`` with the leaves tested in line: the same list, in the same order.

    numba's helper calls itself once for every value of every statement's ``__dict__``
    (names, locations, constants included) only to return ``[]`` for most of them: 1.6
    million calls in one multilateral compile, from the use-def and liveness analyses that
    run after every inlining. Here a variable is appended and a leaf skipped without a call;
    only instructions and containers recurse, in numba's order.
    """
    Var, Inst = ir.Var, ir.Inst
    containers = (list, tuple)

    def rec_list_vars(self, val):
        kind = type(val)
        if kind is dict:
            values = val.values()
        elif kind is list or kind is tuple:
            values = val
        elif isinstance(val, Var):
            return [val]
        elif isinstance(val, Inst):
            return val.list_vars()
        elif isinstance(val, containers):
            values = val
        elif isinstance(val, dict):
            values = val.values()
        else:
            return []
        found = []
        for v in values:
            kind = type(v)
            if kind is Var:
                found.append(v)
            elif kind is str or kind is int or kind is float or v is None or kind is bool:
                continue
            else:
                found.extend(rec_list_vars(self, v))
        return found

    return rec_list_vars


def install() -> dict[str, bool]:
    """Patch the analyses once (where numba has the expected shape); which are patched.

    ``BILATERAL_NUMBA_AS_IS`` (a comma-separated list of ``ssa``, ``liveness``,
    ``call_types``, ``abi_sizes``, ``list_vars``, ``stmt_lists``, ``use_defs``, or ``all``)
    leaves those parts of numba as
    they are: for comparing compile times, or if a numba release ever disagrees with a patch.
    """
    import os

    as_is = {p.strip() for p in os.environ.get("BILATERAL_NUMBA_AS_IS", "").split(",") if p.strip()}
    if "all" in as_is:
        as_is = {"ssa", "liveness", "call_types", "abi_sizes", "list_vars", "stmt_lists",
                 "use_defs"}
    from numba.core import analysis, errors, ir, ir_utils, ssa
    from numba.core.types import functions

    done = {"ssa": getattr(ssa._run_ssa, "_bilateral", False),
            "liveness": getattr(analysis.compute_live_map, "_bilateral", False)}
    needed = ("_iterated_domfronts", "_find_defs_violators", "_CacheListVars", "_make_states",
              "_FreshVarHandler", "_FixSSAVars", "_compute_phi_locations", "_run_ssa_block_pass")
    if "ssa" not in as_is and not done["ssa"] and all(hasattr(ssa, n) for n in needed):
        ORIGINAL["ssa"] = ssa._run_ssa
        run_ssa = _ssa_with_index(ssa, ir, errors, ssa.compute_cfg_from_blocks)
        run_ssa._bilateral = True
        ssa._run_ssa = run_ssa
        done["ssa"] = True
    live_map_shape = analysis.compute_live_map.__code__.co_argcount == 4
    if "liveness" not in as_is and not done["liveness"] and live_map_shape:
        ORIGINAL["liveness"] = analysis.compute_live_map
        bitset_live_map._bilateral = True
        # looked up on the module (postproc) or imported by name (ir_utils' dead-code removal)
        analysis.compute_live_map = bitset_live_map
        if getattr(ir_utils, "compute_live_map", None) is not None:
            ir_utils.compute_live_map = bitset_live_map
        done["liveness"] = True
    from numba.core.base import BaseContext

    done["abi_sizes"] = getattr(BaseContext.get_abi_sizeof, "_bilateral", False)
    if "abi_sizes" not in as_is and not done["abi_sizes"]:
        ORIGINAL["abi_sizes"] = BaseContext.get_abi_sizeof
        BaseContext.get_abi_sizeof = _memoised_abi_sizeof(BaseContext.get_abi_sizeof)
        done["abi_sizes"] = True
    base = functions.BaseFunction
    done["call_types"] = getattr(base.get_call_type, "_bilateral", False)
    if "call_types" not in as_is and not done["call_types"] and base.get_call_type.__code__.co_argcount == 4:
        ORIGINAL["call_types"] = base.get_call_type
        base.get_call_type = _memoised_call_type(base.get_call_type)
        done["call_types"] = True
    done["list_vars"] = getattr(ir.Inst._rec_list_vars, "_bilateral", False)
    original_rec = getattr(ir.Inst, "_rec_list_vars", None)
    rec_shape = original_rec is not None and original_rec.__code__.co_argcount == 2
    if "list_vars" not in as_is and not done["list_vars"] and rec_shape:
        ORIGINAL["list_vars"] = original_rec
        fast = _fast_rec_list_vars(ir)
        fast._bilateral = True
        ir.Inst._rec_list_vars = fast
        done["list_vars"] = True
    _install_use_defs(as_is, done, ir, analysis)
    return done


def _install_use_defs(as_is: set, done: dict, ir, analysis) -> None:
    # the variable lists in one frame and the use-def maps (bilateral._numba_usedefs)
    import sys

    from . import _numba_usedefs as usedefs

    stmt_shape = (ir.Stmt.list_vars.__code__.co_names == ("_rec_list_vars", "__dict__")
                  and ir.Expr.list_vars.__code__.co_names == ("_rec_list_vars", "_kws"))
    done["stmt_lists"] = getattr(ir.Stmt.list_vars, "_bilateral", False)
    if "stmt_lists" not in as_is and not done["stmt_lists"] and stmt_shape:
        ORIGINAL["stmt_lists"] = (ir.Stmt.list_vars, ir.Expr.list_vars)
        collect, stmt_list_vars, expr_list_vars, kind_of = usedefs.fast_list_vars(ir)
        ir.Stmt.list_vars = stmt_list_vars
        ir.Expr.list_vars = expr_list_vars
        done["stmt_lists"] = True
    done["use_defs"] = getattr(analysis.compute_use_defs, "_bilateral", False)
    use_defs_shape = (analysis.compute_use_defs.__code__.co_argcount == 1
                      and hasattr(analysis, "_use_defs_result")
                      and hasattr(analysis, "ir_extension_usedefs"))
    if "use_defs" not in as_is and not done["use_defs"] and use_defs_shape:
        original = ORIGINAL["use_defs"] = analysis.compute_use_defs
        if not done["stmt_lists"]:
            # the use-def maps walk values in line with a table of their own
            collect, _, _, kind_of = usedefs.fast_list_vars(ir)
        fast = usedefs.fast_use_defs(ir, analysis, collect, kind_of)
        # looked up on the module or imported by name
        for name in ("numba.core.analysis", "numba.core.lowering", "numba.core.transforms",
                     "numba.core.ir_utils", "numba.parfors.parfor"):
            module = sys.modules.get(name)
            if module is not None and getattr(module, "compute_use_defs", None) is original:
                module.compute_use_defs = fast
        done["use_defs"] = True


INSTALLED = install()
