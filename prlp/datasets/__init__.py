"""Public-dataset adapters: each turns a dataset folder into a validated **tracks** table.

* :func:`~prlp.datasets.kitti.load_kitti`: KITTI tracking (labels + calibration + OXTS), the
  stand-in for the paper's *City* data.
* :func:`~prlp.datasets.vci.load_vci`: VCI-DUT / VCI-CITR drone tracks seen from every vehicle in
  turn, the stand-in for the paper's *Campus* data.

Positions are in the vehicle frame of DESIGN.md: origin at the rear-axle midpoint, x forward,
y left, metres.
"""

from __future__ import annotations

from prlp.datasets.kitti import load_kitti
from prlp.datasets.vci import load_vci

__all__ = ["load_kitti", "load_vci"]
