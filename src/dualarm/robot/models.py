"""Names of the toolbox's 6-DOF DH models (kept free of the toolbox import, for fast validation)."""

#: 6-DOF DH models of the Robotics Toolbox that can be selected by name
MODEL_NAMES: tuple[str, ...] = ("Puma560", "UR3", "UR5", "UR10", "IRB140", "KR5", "Stanford")
