"""FMI glue: :mod:`.glue` (``GuardedSlave`` base class for pythonfmu slaves),
:mod:`.interface` and :mod:`.dataclass_params` (the declaration of the FMUs' variables),
:mod:`.descriptions` (their fmpy model descriptions and the slaves' registration),
:mod:`.wiring` (the closed loop's connections; not bundled into the FMUs) and
:mod:`.build` (build, post-process and validate FMUs; not needed at run time).

The run-time modules are imported here on purpose: all FMUs in one host process
share the copy of this package that the first FMU loaded, so a later FMU must
not need a module the first one did not import (see ``turbineshell.core``).
"""

from . import dataclass_params, descriptions, glue, interface  # noqa: F401
