"""One case end to end: configuration, co-simulation, files and summary (:mod:`.study`),
the paper's figures (:mod:`.figures`, :mod:`.plots`), Table 1 through the FMUs
(:mod:`.table1`) and the golden reference trajectories (:mod:`.golden`).
"""
