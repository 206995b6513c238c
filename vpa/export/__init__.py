"""Data out: datasets in other projects' formats.

    vpa.export.lerobot   export_lerobot: the LeRobot v3 layout
"""
