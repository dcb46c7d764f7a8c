"""Sweeps and Monte Carlo over a scenario's keys, in-process or on Dask: ``bilateral.sweep``.

``plan`` turns grids, values and random draws into a flat list of points;
``chunk`` runs one chunk of points as batched simulations (the unit of work);
``execute`` runs the chunks in-process or on Dask (``dask_exec``); ``store`` writes
each chunk as it completes and the labelled Zarr dataset at the end;
``command`` is the command line's thin layer. xarray, zarr and (for clusters)
dask and distributed are the ``sweep`` extra, imported only when a sweep runs.
"""

from .plan import DEFAULT_CHUNK, Plan, make_plan


def sweep(scenario, *args, **kwargs):
    """Run a sweep and return its :class:`xarray.Dataset`; see :func:`bilateral.sweeps.execute.sweep`."""
    from .execute import sweep as run

    return run(scenario, *args, **kwargs)


__all__ = ["DEFAULT_CHUNK", "Plan", "make_plan", "sweep"]
