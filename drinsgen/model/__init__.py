"""The model: what defines the data, independent of how it is simulated or estimated.

Physics and conventions (:mod:`.earth` WGS-84, :mod:`.attitude` direction cosines,
:mod:`.rotation` the gimbal's rotation scheme and encoder angles, :mod:`.trajectory` the
ship's motion, :mod:`.imu` sensor grades, :mod:`.faults` fault kinds and scenarios,
:mod:`.error_model` the phi-angle error model, :mod:`.observation` the geometric
constraint z = H x + v and its R), the names and units of everything stored
(:mod:`.sensors`, :mod:`.units`), the :class:`~.scenario.Scenario` that gathers them, the
navigation computer's :class:`~.nominal.NominalModel` and the per-trajectory random streams
(:mod:`.streams`).  Nothing here imports from the other rooms.

Frames and direction cosine matrices, the one convention of the whole package:

* frames: ``n`` the local-level ENU navigation frame at the ship's reference point (``nr``
  where it must be told apart from ``np``, the local-level frame at another point of the
  hull); ``b`` the ship's body frame, right-forward-up; ``s`` (``s_k``) the IMU frame of
  system k, turned by its gimbals; ``s0`` the gimbal base of a system, mounted on the hull
  by M_k = C_{s0}^b; ``i``, ``e`` the inertial and Earth frames of the rates below;
* C_a^b, written ``c_ab`` in code (``c_bn`` for C_b^n, also as a key of
  :meth:`.trajectory.ShipMotion.sample`), takes coordinates in frame a to coordinates in
  frame b: v^b = C_a^b v^a.  Its transpose is C_b^a (``c_ba``), and products chain through
  the frame they share, C_s^n = C_b^n C_s^b.  This is the notation of Groves and of
  Titterton & Weston; libraries that flatten it destination first (``Cnb`` for this same
  C_b^n) read the other way round, so a name taken from one must be turned around;
* ω_ab^c, written ``w_ab_c``, is the rate of frame b relative to frame a in c coordinates
  (``w_nb_b``: the ship's body rate relative to n, in body axes); where the coordinates are
  the obvious ones a local name may drop them (``w_in`` for ω_in^n);
* an attitude error φ is read as C_computed = (I − φ×) C_true
  (:func:`.attitude.attitude_error`), the phi-angle convention of :mod:`.error_model`.
"""
