"""Exact discrete delay margin of any linearised loop: blocks of any roster, delayed links.

:mod:`bilateral.analysis.discrete_loop` (network world) and
:mod:`bilateral.analysis.teleop_loop` (teleop world) close one loop of two sides: the
Jacobians of the one-sample map are general (``discrete_loop._jacobian`` perturbs any
``step(state, u) -> (state', y)``; :func:`~bilateral.analysis.two_port_worlds.block_from_step`
wraps any side), but their margins multiply the master's response by the slave's
(``L0 = H_m G_s``, ``L = G_fb G_bf``). Here the same exact test is written for a
:class:`~bilateral.analysis.loop_parts.LoopParts` of any number of blocks and devices:

Cut every link with a delay (the channels, ``N_l >= 1``), keep the delay-free links
closed, and let ``L(z)`` be the response from the cut links' targets to their sources
(:func:`~bilateral.analysis.two_port.loop_response` of the cut loop). With every channel
delayed ``N`` samples the loop closes as

    det(I - z^-N L(z)) = 0

so, with ``lambda_i(e^jθ)`` the eigenvalues of ``L``:

* every ``N`` (delay-independent): the cut loop Schur and ``max_i |lambda_i| < 1`` on the circle;
* otherwise the smallest destabilising common delay is ``N* = (arg lambda_i mod 2π) / θ``
  over the frequencies where ``|lambda_i| = 1`` (the loop stable at ``N = 0``).

For a two-sided loop (master and slave joined by one channel each way, nothing delay-free
between them) ``det(I - z^-N L) = det(I - z^-2N G_fb G_bf)``: ``N*`` is half the round-trip
margin of ``teleop_loop.teleop_margin`` (``tests/test_nport.py`` checks it).
"""

from __future__ import annotations

import math

import numpy as np

from .loop_parts import Link, LoopParts
from .two_port import loop_response, state_space


def _cut(parts: LoopParts) -> tuple[LoopParts, tuple[Link, ...]]:
    """The loop with its delayed links removed (their targets become inputs), and those links."""
    delayed = tuple(ln for ln in parts.links if ln.delay_samples > 0)
    kept = tuple(ln for ln in parts.links if ln.delay_samples == 0)
    return LoopParts(parts.blocks, kept, parts.period_s, parts.notes, parts.ports), delayed


def cut_loop_gain(parts: LoopParts, theta: np.ndarray) -> np.ndarray:
    """``L(e^jθ)`` from the delayed links' targets to their sources, shape (len(θ), n_l, n_l)."""
    cut, delayed = _cut(parts)
    resp = loop_response(cut, np.asarray(theta, dtype=float) / (2.0 * math.pi * parts.period_s))
    rows = [cut.outputs.index(ln.source) for ln in delayed]
    cols = [cut.inputs.index(ln.target) for ln in delayed]
    return resp[:, rows][:, :, cols]


def _eigs(parts: LoopParts, theta) -> np.ndarray:
    lam = np.linalg.eigvals(cut_loop_gain(parts, np.atleast_1d(theta)))
    return np.take_along_axis(lam, np.argsort(-np.abs(lam), axis=1), axis=1)


def spectral_radius_at(parts: LoopParts, delay_samples: int) -> float:
    """Spectral radius of the whole loop with every delayed link set to ``delay_samples``
    (shift registers, :func:`~bilateral.analysis.two_port.state_space`): the direct check."""
    links = tuple(Link(ln.source, ln.target, delay_samples if ln.delay_samples > 0 else 0)
                  for ln in parts.links)
    a = state_space(LoopParts(parts.blocks, links, parts.period_s, parts.notes, parts.ports))[0]
    return float(np.abs(np.linalg.eigvals(a)).max()) if a.size else 0.0


def link_margin(parts: LoopParts, n_grid: int = 4001, bisections: int = 30) -> dict:
    """Exact discrete margin on a common delay of every channel of ``parts`` (module doc).

    Returns
    -------
    dict
        ``links`` (the delayed links, ``source -> target``), ``cut_spectral_radius`` (the loop
        without its channels), ``stable_without_delay``, ``sup_loop_eigenvalue``,
        ``delay_independent``, ``margin_samples`` (per link: ``inf`` if delay-independent, 0 if
        unstable at ``N = 0``), ``margin_s`` and ``crossing_hz``.
    """
    cut, delayed = _cut(parts)
    if not delayed:
        raise ValueError("link_margin: the loop has no delayed link (nothing to cut)")
    a_cut = state_space(cut)[0]
    rho_cut = float(np.abs(np.linalg.eigvals(a_cut)).max()) if a_cut.size else 0.0
    stable0 = spectral_radius_at(parts, 0) < 1.0
    # the open interval (0, π): the grid of loop_response stops short of Nyquist
    theta = np.linspace(1e-4, math.pi * (1 - 1e-9), n_grid)
    lam = _eigs(parts, theta)
    mag = np.abs(lam)
    sup = float(mag.max())
    independent = bool(rho_cut < 1 and sup < 1 and stable0)
    margin, crossings = math.inf, []
    if not stable0:
        margin = 0.0
    elif not independent:
        for i in range(lam.shape[1]):
            for j in np.flatnonzero(np.diff(np.sign(mag[:, i] - 1.0)) != 0):
                lo, hi = theta[j], theta[j + 1]
                f_lo = abs(_eigs(parts, lo)[0, i]) - 1.0
                for _ in range(bisections):
                    mid = 0.5 * (lo + hi)
                    f_mid = abs(_eigs(parts, mid)[0, i]) - 1.0
                    lo, f_lo, hi = (mid, f_mid, hi) if (f_mid > 0) == (f_lo > 0) else (lo, f_lo, mid)
                th = 0.5 * (lo + hi)
                arg = np.angle(_eigs(parts, th)[0, i]) % (2 * math.pi)
                crossings.append(th / (2 * math.pi * parts.period_s))
                margin = min(margin, float(arg / th))
    return {"links": [f"{ln.source} -> {ln.target}" for ln in delayed],
            "cut_spectral_radius": rho_cut, "stable_without_delay": stable0,
            "sup_loop_eigenvalue": sup, "delay_independent": independent,
            "margin_samples": margin, "margin_s": margin * parts.period_s,
            "crossing_hz": crossings}
