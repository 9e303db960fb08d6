"""The demo (orchestration layer): the platform end to end, two nights, on embedded stores.

``prlp demo`` (:mod:`prlp.commands.demo`) calls :func:`run_demo`; see :mod:`flows.demo.run`.
Modules: :mod:`~flows.demo.workspace` (the throw-away project), :mod:`~flows.demo.inputs`
(fleet history and the nights' bags), :mod:`~flows.demo.nights` (one nightly flow run, predict
with the champion), :mod:`~flows.demo.progress` (stage lines), :mod:`~flows.demo.collect`
(each night read back from the project) and :mod:`~flows.demo.summary` (what each night
measured, printed for a safety reviewer).
"""

from flows.demo.run import DEMO_PARAMS, FLEET, PUBLIC, run_demo
from flows.demo.summary import DemoSummary, NightSummary

__all__ = ["DEMO_PARAMS", "FLEET", "PUBLIC", "DemoSummary", "NightSummary", "run_demo"]
