"""Everything around the physics core, by concern.

* :mod:`orchestration.cosim`: FMU handles and the master algorithm;
* :mod:`orchestration.case`: one case end to end, the figures, Table 1, golden files;
* :mod:`orchestration.campaign`: the brute-force campaign (definition, store, scheduler,
  report, command line);
* :mod:`orchestration.interop`: building the FMUs, OSP/SSP, compliance, interface tables;
* :mod:`orchestration.analysis`: calibration, sensitivity, controller design;
* :mod:`orchestration.run` (the main command) and :mod:`orchestration.process` (how every
  command stops: signals and exit status).

The fault model is :mod:`turbineshell.faults`.
"""
