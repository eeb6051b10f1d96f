"""Drake LeafSystems and small diagrams of the Drake layer (push controller, arm simulation).

The station itself is :func:`rearrange_drake.robot.station.MakeRearrangementStation`. Import the
modules here directly (e.g. ``rearrange_drake.robot.systems.push_controller``); this package imports
nothing at import time, so importing it does not load Drake.
"""
