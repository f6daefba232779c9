"""terramem-fleet: a Ray front end for terramem's map/reduce exemplar-bank build.

``python -m terramem_fleet build --logs DIR --bank OUT`` replays every drive
log in its own Ray task (``terramem replay --partial``), merges the partial
banks in a tree of Ray tasks (``terramem merge --partial``) and builds the
bank on the driver (``terramem merge --bank``). See :mod:`terramem_fleet.cli`.
"""

__version__ = "0.1.0"

__all__ = ["__version__"]
