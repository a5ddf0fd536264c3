"""Names of the toolbox's 6-DOF DH models and their default home postures.

Kept free of the toolbox import, for fast validation.
"""

#: 6-DOF DH models of the Robotics Toolbox that can be selected by name
MODEL_NAMES: tuple[str, ...] = ("Puma560", "UR3", "UR5", "UR10", "IRB140", "KR5", "Stanford")

#: Default home posture of each model, in degrees (the Stanford arm's third
#: joint is prismatic: mm): a dexterous elbow-up welding posture well inside
#: the joint limits, the flange's z axis horizontal and pointing away from
#: the base and its x axis pointing down, so that two arms facing each other
#: hold tool and workpiece between them with the default
#: ``frames.master_end_to_slave_tool`` (a half turn about x) and no wrist
#: roll.  Used when ``home_q_deg`` is not given (``Arm.q_home`` in SI).  With
#: the Yoshikawa manipulability of the flange and the smallest distance to a
#: joint limit:
#:
#: ========  ================================  ==============  ============
#: model     home posture (deg)                manipulability  limit margin
#: ========  ================================  ==============  ============
#: Puma560   0, 45, -180, 0, 45, 0 (its qn)    0.079           45 deg
#: UR3       0, -70, 110, -40, 90, -90         0.012           70 deg
#: UR5       0, -60, 90, -30, 90, -90          0.092           90 deg
#: UR10      0, -60, 90, -30, 90, -90          0.28            90 deg
#: IRB140    0, -25, 5, 0, -70, 180            0.067           50 deg
#: KR5       0, -60, 50, 0, -80, 180           0.20            50 deg
#: Stanford  0, 100, 900 mm, 0, -10, 90        0.14            70 deg, 370 mm
#: ========  ================================  ==============  ============
#:
#: (The UR3 bends more than the UR5 and UR10: the paper path's 0.1 m swing
#: is a larger part of its 0.59 m reach.)
HOME_POSTURES_DEG: dict[str, tuple[float, ...]] = {
    "Puma560": (0.0, 45.0, -180.0, 0.0, 45.0, 0.0),
    "UR3": (0.0, -70.0, 110.0, -40.0, 90.0, -90.0),
    "UR5": (0.0, -60.0, 90.0, -30.0, 90.0, -90.0),
    "UR10": (0.0, -60.0, 90.0, -30.0, 90.0, -90.0),
    "IRB140": (0.0, -25.0, 5.0, 0.0, -70.0, 180.0),
    "KR5": (0.0, -60.0, 50.0, 0.0, -80.0, 180.0),
    "Stanford": (0.0, 100.0, 900.0, 0.0, -10.0, 90.0),
}
