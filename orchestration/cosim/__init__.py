"""Driving the FMUs: checked handles on fmpy instances (:mod:`.fmi`) and the master
algorithm of the closed loop (:mod:`.master`).
"""
