"""The model: what defines the data, independent of how it is simulated or estimated.

Physics and conventions (:mod:`.earth` WGS-84, :mod:`.attitude` direction cosines,
:mod:`.rotation` the gimbal's rotation scheme and encoder angles, :mod:`.trajectory` the
ship's motion, :mod:`.imu` sensor grades, :mod:`.faults` fault kinds and scenarios,
:mod:`.error_model` the phi-angle error model, :mod:`.observation` the geometric
constraint z = H x + v and its R), the names and units of everything stored
(:mod:`.sensors`, :mod:`.units`), the :class:`~.scenario.Scenario` that gathers them, the
navigation computer's :class:`~.nominal.NominalModel` and the per-trajectory random streams
(:mod:`.streams`).  Nothing here imports from the other rooms.
"""
