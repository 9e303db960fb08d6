"""Drive recordings: reading (rosbags AnyReader), sensors file, decoding, writing, ingest.

Modules, in data-flow order:

* :mod:`~prlp.bags.sensors`: the sensors file (role → topic, base frame, fallback extrinsics).
* :mod:`~prlp.bags.reader`: open any bag format, content hash (bag id), summary, safe message
  iteration (every failure a :class:`~prlp.errors.BagError` naming the bag).
* :mod:`~prlp.bags.decode`: PointCloud2 / Image / CameraInfo / TF / Detection2DArray → numpy.
* :mod:`~prlp.bags.ego`: ego motion from odometry or GPS + IMU (:func:`read_ego_motion`).
* :mod:`~prlp.bags.stream`: :func:`iter_frames`, the time-aligned :class:`SensorFrame` stream.
* :mod:`~prlp.bags.frames`: the frame contract with perception.
* :mod:`~prlp.bags.integrity`: mcap CRCs and JPEG structure (corrupt bytes are bad input).
* :mod:`~prlp.bags.ingest`: :func:`ingest_bag` (pure, per bag) and :func:`ingest_bags` (a store).
* :mod:`~prlp.bags.partitions`: the per-bag tracks partitions + manifest, and
  :func:`~prlp.bags.partitions.collect_tracks` (what the pipeline reads).
* :mod:`~prlp.bags.write`, :mod:`~prlp.bags.msgs`, :mod:`~prlp.bags.fixtures`: writing bags in
  the three formats (used by the simulator and the tests).
"""
