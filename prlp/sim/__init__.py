"""Synthetic drives: simulated pedestrians, ego motion and sensors, recorded as bags.

* :mod:`~prlp.sim.agents`: interacting pedestrians (intent state machine + social force:
  wait at the kerb, accept a gap, yield, hurry, walk in groups) and an ego vehicle (IDM speed
  control, yielding, stop lines, turns), stepped jointly at 10 Hz.
* :mod:`~prlp.sim.scenes`: the layouts and populations of an ``urban`` four-way intersection
  and a ``campus`` shared road.
* :mod:`~prlp.sim.fleet`: scenes as worlds (for bags) or directly as perceived tracks (the
  fleet history).
* :mod:`~prlp.sim.calibration`: speed, acceleration and TTC distributions of a features
  table, compared with the real datasets' (``tests/test_sim.py``).
* :mod:`~prlp.sim.world`: the sampled world (scripted scenarios, tracks replay);
  :mod:`~prlp.sim.drive`: a world recorded as a bag with :mod:`~prlp.sim.lidar` and
  :mod:`~prlp.sim.camera`.
"""
