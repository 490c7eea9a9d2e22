"""Packaging and interoperability: building the FMUs (:mod:`.fmus`, :mod:`.build`), the
OSP and SSP systems (:mod:`.ssp`), the compliance checks (:mod:`.compliance`) and the
generated interface tables (:mod:`.interface_tables`).
"""
