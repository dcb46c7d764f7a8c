"""Faster cold compiles, part two: numba's variable lists and use-def maps in fewer calls.

After every pass that changes the IR numba runs its ``PostProcessor``, whose use-def
analysis (``numba.core.analysis.compute_use_defs``) lists the variables of every
statement twice (once for an assignment's value, once for the whole statement, which
lists the value again), each list built by ``Inst._rec_list_vars`` calling itself for
every value of a statement's ``__dict__``. In a cold compile of the arm world's 3-joint
preset that is 683 use-def analyses, 210 thousand ``list_vars`` calls and a million calls
of the helper (cProfile of ``bilateral.simulate`` in an empty cache, numba 0.68).

Two patches, each giving the same lists, sets and orders as numba's code:

* **Variables of a statement in one frame** (:func:`fast_list_vars`): the kind of each
  value (variable, instruction, sequence, mapping, leaf) is decided once per Python type,
  in numba's order of ``isinstance`` tests, and kept in a table; statements and
  expressions whose ``list_vars`` is numba's default are walked in line, so a statement
  costs one call instead of one per attribute. Any other instruction (a parfor, say)
  is asked for its own ``list_vars``, as numba does.
* **Use-def maps** (:func:`fast_use_defs`): ``compute_use_defs`` with an assignment's
  value listed once: the statement's list is the value's list followed by the target
  when the statement's attributes are numba's ``value, target, loc`` (in that order);
  otherwise the statement is listed as numba does. The sets are filled in numba's order,
  so even their iteration order is the same.

Measured (``python bench/numba_passes_ab.py``: the first ``simulate`` in fresh processes and
empty caches, the variants alternated; both patches on against both off): Python function
calls of the compile (cProfile, a count that does not move with the load) 27.1 against
23.9 million for the arm's 3-joint single run, 18.1 against 16.2 million for the network
world's ``delay-step`` and 20.9 against 18.7 million for the teleop world's ``compare-wall``
(batches of 8): 11-12 % fewer. CPU time, best of each variant in three alternated runs on the
loaded 2-core machine (load 3-5), both off over both on: arm 1.04 / 1.09 / 1.39, ``delay-step``
1.00 / 1.04 / 1.01, ``compare-wall`` 1.06 / 1.19 / 1.16, while one variant's own runs spread
by 30-100 %; a fourth run at load 1-1.5: 1.07 / 1.05 / 1.06 (8.9 / 7.3 / 8.4 s CPU with
the patches, 9.5 / 7.7 / 9.0 s without): about 4-6 % less CPU.
"""

from __future__ import annotations

# kinds of a value inside a statement, decided in numba's order of isinstance tests
_LEAF, _VAR, _STMT, _EXPR, _INST, _SEQ, _MAP = range(7)


def fast_list_vars(ir):
    """``(collect, stmt_list_vars, expr_list_vars, kind_of)``: numba's variable lists in line.

    ``collect(values, found)`` appends to ``found`` the variables of ``values`` exactly as
    ``Inst._rec_list_vars`` would return them (depth first, in order). ``stmt_list_vars``
    and ``expr_list_vars`` replace ``Stmt.list_vars`` and ``Expr.list_vars``
    (``self._rec_list_vars(self.__dict__)`` and ``self._rec_list_vars(self._kws)``);
    ``kind_of(type)`` is the kind a value of that type is walked as. A type's kind is kept
    from its first sight: a class whose ``list_vars`` is replaced afterwards keeps its kind.
    ``Inst._rec_list_vars`` itself, which few callers use now, stays as it is.
    """
    Var, Inst, Stmt, Expr = ir.Var, ir.Inst, ir.Stmt, ir.Expr
    kinds: dict[type, int] = {}

    def stmt_list_vars(self):
        found: list = []
        collect(self.__dict__.values(), found)
        return found

    def expr_list_vars(self):
        found: list = []
        collect(self._kws.values(), found)
        return found

    stmt_list_vars._bilateral = expr_list_vars._bilateral = True
    default_rec = Inst._rec_list_vars

    def classify(kind: type) -> int:
        if issubclass(kind, Var):
            code = _VAR
        elif issubclass(kind, Inst):
            # walked in line only where both list_vars and its helper are the defaults
            own = kind.list_vars
            if kind._rec_list_vars is not default_rec:
                code = _INST
            elif own is stmt_list_vars and issubclass(kind, Stmt):
                code = _STMT
            elif own is expr_list_vars and issubclass(kind, Expr):
                code = _EXPR
            else:
                code = _INST
        elif issubclass(kind, (list, tuple)):
            code = _SEQ
        elif issubclass(kind, dict):
            code = _MAP
        else:
            code = _LEAF
        kinds[kind] = code
        return code

    def collect(values, found) -> None:
        for v in values:
            code = kinds.get(type(v))
            if code is None:
                code = classify(type(v))
            if code == _LEAF:
                continue
            if code == _VAR:
                found.append(v)
            elif code == _EXPR:
                collect(v._kws.values(), found)
            elif code == _STMT:
                collect(v.__dict__.values(), found)
            elif code == _SEQ:
                collect(v, found)
            elif code == _MAP:
                collect(v.values(), found)
            else:
                found.extend(v.list_vars())

    def kind_of(kind: type) -> int:
        code = kinds.get(kind)
        return classify(kind) if code is None else code

    return collect, stmt_list_vars, expr_list_vars, kind_of


def fast_use_defs(ir, analysis, collect, kind_of):
    """``numba.core.analysis.compute_use_defs`` listing an assignment's value once.

    For each block, ``defmap`` holds the variables an assignment defines (its target,
    unless the value reads it) and ``usemap`` those read before any definition in the
    block: ``use = {v : v in list_vars(stmt), v not yet in def}`` statement by statement.
    """
    Assign, Var, Expr = ir.Assign, ir.Var, ir.Expr
    no_vars = (ir.Arg, ir.Const, ir.Global, ir.FreeVar)
    result = analysis._use_defs_result
    assign_keys = ("value", "target", "loc")

    def compute_use_defs(blocks):
        extensions = analysis.ir_extension_usedefs
        var_use_map = {}
        var_def_map = {}
        for offset, ir_block in blocks.items():
            var_use_map[offset] = use_set = set()
            var_def_map[offset] = def_set = set()
            for stmt in ir_block.body:
                kind = type(stmt)
                if kind in extensions:
                    extensions[kind](stmt, use_set, def_set)
                    continue
                if kind is Assign and kind_of(kind) == _STMT:
                    value = stmt.value
                    if type(value) is Expr and kind_of(Expr) == _EXPR:
                        rhs: list = []
                        collect(value._kws.values(), rhs)
                    elif isinstance(value, ir.Inst):
                        rhs = value.list_vars()
                    elif isinstance(value, Var):
                        rhs = [value]
                    elif isinstance(value, no_vars):
                        rhs = []
                    else:
                        raise AssertionError("unreachable", type(value))
                    target = stmt.target
                    tname = target.name
                    for var in rhs:
                        if var.name == tname:
                            break
                    else:
                        def_set.add(tname)
                    if tuple(stmt.__dict__) == assign_keys and type(target) is Var:
                        # the statement's list: the value's, then the target (loc is a leaf)
                        for var in rhs:
                            if var.name not in def_set:
                                use_set.add(var.name)
                        if tname not in def_set:
                            use_set.add(tname)
                        continue
                elif isinstance(stmt, Assign):
                    # numba's own steps for an assignment of another shape
                    value = stmt.value
                    if isinstance(value, ir.Inst):
                        rhs_set = set(var.name for var in value.list_vars())
                    elif isinstance(value, Var):
                        rhs_set = {value.name}
                    elif isinstance(value, no_vars):
                        rhs_set = ()
                    else:
                        raise AssertionError("unreachable", type(value))
                    if stmt.target.name not in rhs_set:
                        def_set.add(stmt.target.name)
                for var in stmt.list_vars():
                    if var.name not in def_set:
                        use_set.add(var.name)
        return result(usemap=var_use_map, defmap=var_def_map)

    compute_use_defs._bilateral = True
    return compute_use_defs

