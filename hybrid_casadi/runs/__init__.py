"""Running many independent tasks: one engine interface (serial or Dask) and a result store.

* `engines`: `SerialEngine` (the plain loop in this process) and `DaskEngine` (a
  ``distributed.LocalCluster`` on 127.0.0.1 with ``scheduler="local"``, or an existing
  cluster at ``tcp://HOST:PORT``); both stream ``(key, result)`` pairs as tasks finish.
* `store`: one atomically written JSON file per finished task, a manifest, and resume
  (a rerun skips every task whose inputs are unchanged).

Used by ``hybrid-casadi workspace --model ...`` (`hybrid_casadi.mech_workspace`) and
``hybrid-casadi batch --scheduler ...`` (`hybrid_casadi.batch`).
"""

from .engines import DaskEngine, Engine, SerialEngine, make_engine
from .store import TaskStore, fingerprint

__all__ = ["DaskEngine", "Engine", "SerialEngine", "TaskStore", "fingerprint", "make_engine"]
