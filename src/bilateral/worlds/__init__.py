"""The worlds: one module per physical set-up, each the whole of its world.

A world module holds its scenario sections (``SECTIONS``), the row layouts of its
parameter and state arrays (``P_LAYOUT``, ``S_LAYOUT``, assembled from the blocks'
declarations), its sample as step functions in the numbered order of its docstring,
its compiled entries and ``LOOP`` (:class:`bilateral.sim.loop.LoopSpec`), its
real-time sides (``RT_SIDES``, where it has a two-process form), the packing of a
batch into its arrays and its runner ``simulate_<world>``. What every world shares
(chunks, recording, health, segments, the loop driver, the generic
:func:`bilateral.sim.simulate`) stays in :mod:`bilateral.sim`. The registry
(:mod:`bilateral.scenarios.worlds`) imports each module by name.
"""
