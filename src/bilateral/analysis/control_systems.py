"""The loops as python-control systems: ``linear_system(scenario)``.

The same linearisation as :func:`bilateral.analysis.two_port.hybrid_model` (the
world's kernels around rest, :mod:`bilateral.analysis.two_port_worlds`), as one
discrete-time ``control.StateSpace`` with the sample period as ``dt``, the channel
delays as shift registers, inputs ``f_h`` (operator force on the master) and
``f_e`` (force of the slave on the environment; the environment pushes with
``-f_e``), and the loop's signals as named outputs (``x_m``, ``v_m``, ``x_s``,
``v_s``, the force estimates ``f_m_hat``, ``f_s_hat``, the currents, and for the
network world the sent and received packets). So ``control.bode(sys[["v_m"],
["f_h"]])``, ``control.step_response(sys)`` and ``control.margin`` work on it.

python-control is an optional dependency (the ``control`` extra, also in ``test``):
it pulls scipy only, which ``bilateral`` already needs, but it is a second
numerical stack for one function, and the hybrid matrix, the measurement and the
command do not need it. Without it this function raises one clear error.
"""

from __future__ import annotations

from ..errors import ConfigError
from .two_port import loop_parts, state_space


def linear_system(scenario, name: str | None = None, operating_point: str = "rest"):
    """The scenario's linearised loop as a discrete ``control.StateSpace``.

    Parameters
    ----------
    scenario : Scenario
        Of a world with a two-port model (``bilateral``, ``network``, ``teleop``).
    name : str, optional
        System name (default: the scenario's).
    operating_point : str
        ``"rest"`` or ``"contact"`` (:func:`bilateral.analysis.two_port.loop_parts`).

    Returns
    -------
    control.StateSpace
        ``dt = sim.period_s``; inputs ``("f_h", "f_e")``; outputs as listed above.

    Raises
    ------
    ConfigError
        python-control is not installed, or the world has no two-port model.
    """
    try:
        import control
    except ImportError:
        raise ConfigError("python-control", "the package 'control' is not installed",
                          "pip install 'bilateral[control]'") from None
    parts = loop_parts(scenario, operating_point)
    a, b, c, d = state_space(parts)
    return control.ss(a, b, c, d, parts.period_s, inputs=list(parts.inputs),
                      outputs=list(parts.outputs), name=name or scenario.name)
