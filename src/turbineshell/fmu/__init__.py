"""FMI glue: :mod:`.glue` (``GuardedSlave`` base class for pythonfmu slaves) and :mod:`.build`
(build, post-process and validate FMUs).  Nothing is imported here so that the FMU runtime
only loads what a slave script imports."""
