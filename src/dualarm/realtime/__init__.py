"""Real time: the loop on robots (:mod:`~dualarm.realtime.drive`), the robot contract and its implementations
(:mod:`~dualarm.realtime.interface`, :mod:`~dualarm.realtime.ur` over RTDE through ur_rtde), and an emulated UR
(:mod:`~dualarm.realtime.emulator`, :mod:`~dualarm.realtime.rtde_protocol`)."""
