"""The record of one teleoperation scheme: what the rest of the house needs to know about it.

Each scheme's block file (:mod:`.pp`, :mod:`.pf`, :mod:`.fourch`, :mod:`.wave`,
:mod:`.tdpa`) declares its :class:`Scheme` beside its laws; :mod:`.params` collects them
in :data:`~.params.RECORDS`, whose order gives each scheme its code (the value of the
``scheme`` parameter row the compiled loop selects on). Everything else is derived
from the records: ``controller.scheme``'s choices, which fields belong to which scheme
(opt-in: a field no record names, and not in :data:`COMMON_FIELDS`, belongs to no
scheme, and a test says so), which schemes have a linear loop (``bilateral
stability``'s exact margins), the labels of the gains in printed reports, and the
compiled selection of the element's law on each side (:func:`select_law`).

The laws of a scheme, one per side, have one signature (the ``teleop`` world calls
them; :data:`LAW_ARGS`)::

    law(p, c, s, i, st, x, v, f_own, x_rx, v_rx, a_rx, f_rx, w_rx, friction_rx) -> (f, wave_out)

``p``, ``s``: the parameter and state arrays, ``i`` the lane; ``c``: the first row of
the controller band (the gains are ``p[c + P_KP, i]``, ... with the offsets below);
``st``: the first of the :data:`SCHEME_STATE_ROWS` state rows the slave's law may keep
(the wave scheme's reference); on the master the first row of the predictors' band
(:data:`.predictors.STATE`: the slave model the Smith predictor, CDOB and MMT read);
``x``, ``v``: the side's position and velocity estimates; ``f_own``: its measured
external force (the operator's ``f_h`` on the master, the environment's ``f_e`` on the
slave); ``x_rx`` .. ``f_rx``: the peer's position,
velocity, acceleration and force as received; ``w_rx``: the received wave variable,
low-passed; ``friction_rx``: the devices' known friction at the received velocity (0 with
the DOB on). It returns the force command (N) and the wave variable to send (0 for a
scheme without waves).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

from numba import njit

from ...layout import declare

# the fields of TeleopParams every scheme has: the choice itself and the devices' set-up
# (force measurement, DOB inner loop), not a law's gain; declared here, not implied
COMMON_FIELDS = ("scheme", "force_source", "dob_enabled")

# parameter rows of the controller band (packed by params.pack_teleop); the laws read
# their gains at these offsets from the band's first row
PARAMS = declare("teleop controller", "scheme", "kp", "kd", "damp_m", "damp_s", "kf", "ideal_force",
                 "dob", "c2", "c3", "c5", "c6", "mass_ff", "b_wave", "wave_pole", "drift", "tdpa_pf",
                 "tdpa_on", "period", "pred_delay", "model_xv", "model_vv", "model_gx", "model_gv",
                 "cdob_pole", "mmt_wall", "mmt_mu", "mmt_pole")
(P_SCHEME, P_KP, P_KD, P_DAMP_M, P_DAMP_S, P_KF, P_IDEAL_FORCE, P_DOB, P_C2, P_C3, P_C5, P_C6,
 P_MASS_FF, P_B_WAVE, P_WAVE_POLE, P_DRIFT, P_TDPA_PF, P_TDPA_ON, P_PERIOD, P_PRED_DELAY,
 P_MODEL_XV, P_MODEL_VV, P_MODEL_GX, P_MODEL_GV, P_CDOB_POLE, P_MMT_WALL, P_MMT_MU,
 P_MMT_POLE) = PARAMS.offsets
N_PARAMS = PARAMS.size

# state rows the world keeps for the slave's law (the wave reference x_sd, v_sd)
SCHEME_STATE_ROWS = 2
LAW_ARGS = ("p", "c", "s", "i", "st", "x", "v", "f_own", "x_rx", "v_rx", "a_rx", "f_rx", "w_rx",
            "friction_rx")


@dataclass(frozen=True)
class LawChoice:
    """Laws that are other records' laws, chosen per element by a flag row of the controller band.

    ``tdpa``'s force is ``pp``'s or ``pf``'s (``controller.tdpa_base``): declared so, the
    compiled selection (:func:`select_law`) reuses those laws' outputs, already computed for
    their own codes, instead of inlining a second copy of each.

    Attributes
    ----------
    flag : int
        The offset of the flag row in the controller band (``P_TDPA_PF``, ...).
    high, low : tuple of (master law, slave law)
        The laws where ``p[c + flag, i] > 0.5``, and otherwise.
    """

    flag: int
    high: tuple[Callable, Callable]
    low: tuple[Callable, Callable]


@dataclass(frozen=True)
class Scheme:
    """One scheme of the ``teleop`` world.

    Attributes
    ----------
    name : str
        Its value of ``controller.scheme``.
    title : str
        What it is, in a few words (``controller.scheme``'s doc).
    fields : tuple of str
        The fields of ``TeleopParams`` it owns, besides :data:`COMMON_FIELDS`: only these
        may be set away from their defaults under it, and ``bilateral show`` prints only
        these (and the common ones) for it.
    linear : bool
        Whether its loop is linear once the plants' nonlinear parts are removed, so that
        ``bilateral stability`` gives exact delay margins (``analysis/teleop_loop.py``).
    gain_labels : tuple of (str, str)
        ``(field, label)`` of the gains printed in reports (``bilateral stability``), in
        this order, each with the field's unit.
    master, slave : numba functions (``inline="always"``)
        Its laws, of the signature in the module docstring.
    passivity : bool
        Whether the time-domain passivity controllers act on its forces (``tdpa``; their
        observers run under every scheme).
    choice : LawChoice or None
        Where its laws are a choice between other records' laws: the compiled selection
        then selects between theirs (``master``, ``slave`` are the same choice written out,
        for a direct call; ``tests/test_teleop.py`` checks that the two agree to the bit).
    """

    name: str
    title: str
    fields: tuple[str, ...]
    linear: bool
    gain_labels: tuple[tuple[str, str], ...]
    master: Callable
    slave: Callable
    passivity: bool = False
    choice: LawChoice | None = None

    def __post_init__(self) -> None:
        for field, _label in self.gain_labels:
            if field not in self.fields:
                raise ValueError(f"scheme {self.name!r}: gain label of {field!r}, a field it does not own")

    def owns(self, field: str) -> bool:
        """Whether ``controller.<field>`` belongs to this scheme (its own or a common field)."""
        return field in self.fields or field in COMMON_FIELDS


def select_law(records: Sequence[Scheme], side: str) -> Callable:
    """``law(scheme, p, c, s, i, st, ...)``: the ``side`` law of the element's scheme.

    Every distinct law runs and the element's is selected (selects, not branches: a
    batch of mixed schemes vectorises); the last record's law is the default. numba
    inlines a kernel only where the compiled code reads it as a constant (a global or a
    closure's free variable), so the selection is generated as one flat function whose
    globals are the laws: after inlining it is the selection one would write out by
    hand (a chain of nested closures would do the same with a copy of every argument per
    level, about 10 % more of the teleop world's compiled code).

    A law that several records share (``pp``'s slave law is that of ``smith``, ``cdob`` and
    ``mmt``) is called once and selected for all of their codes: the same value for every
    code, and one inlined copy for numba to type and lower instead of one per record (the
    world's cold compile, ``bench/compile_times.py``). So a law runs once per sample and
    element whichever records name it, which a law that keeps state needs. A record with a
    :class:`LawChoice` (``tdpa``) selects between the outputs of the two laws it names.
    """
    if side not in ("master", "slave"):
        raise ValueError(f"side {side!r}; allowed: 'master', 'slave'")
    side_index = 0 if side == "master" else 1
    # the distinct laws in the order of their first use, and each record's output as an
    # expression of theirs: its own law's, or (a LawChoice) a select of two of them
    distinct: list[Callable] = []

    def output(law: Callable) -> str:
        index = next((j for j, known in enumerate(distinct) if known is law), None)
        if index is None:
            distinct.append(law)
            index = len(distinct) - 1
        return f"{{0}}{index}"

    exprs = []
    for r in records:
        if r.choice is None:
            exprs.append(output(getattr(r, side)))
        else:
            high, low = output(r.choice.high[side_index]), output(r.choice.low[side_index])
            exprs.append(f"({high} if p[c + {r.choice.flag}, i] > 0.5 else {low})")
    # the codes of each distinct output; the last record's output is the default (the final else)
    groups: dict[str, list[int]] = {}
    for code, expr in enumerate(exprs):
        groups.setdefault(expr, []).append(code)
    default = exprs[-1]
    others = [e for e in groups if e != default]

    def chain(var: str) -> str:
        tests = [f"{e.format(var)} if " + " | ".join(f"(scheme == {code})" for code in groups[e])
                 for e in others]
        return " else ".join([*tests, default.format(var)])

    args = ", ".join(LAW_ARGS)
    source = "\n".join([f"def select_{side}_law(scheme, {args}):",
                         *(f"    f{j}, w{j} = law{j}({args})" for j in range(len(distinct))),
                         f"    return ({chain('f')}), ({chain('w')})"])
    return _generated(source, f"select_{side}_law", {f"law{j}": law for j, law in enumerate(distinct)})


def select_passivity(records: Sequence[Scheme]) -> Callable:
    """``on(scheme)``: whether the element's scheme applies the passivity controllers
    (generated as :func:`select_law` is: one comparison per record that has them)."""
    codes = [code for code, r in enumerate(records) if r.passivity]
    test = " | ".join(f"(scheme == {code})" for code in codes) or "False"
    return _generated(f"def passivity_on(scheme):\n    return {test}", "passivity_on", {})


def _generated(source: str, name: str, namespace: dict) -> Callable:
    """The inlined numba function ``name`` defined by ``source`` with ``namespace`` as its globals."""
    exec(compile(source, f"<teleop {name}>", "exec"), namespace)  # noqa: S102
    return njit(inline="always")(namespace[name])
