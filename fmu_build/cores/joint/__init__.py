"""The joint core of the FMI layer: the pulley joint of :mod:`tcp_muscle.model.pulley` (an
antagonistic pair's two tendons, inertia and damping) in C, behind the same FMI 3.0 and FMI 2.0
layers as the muscle's and the controller's cores, Co-Simulation only. ``joint_core.c``
implements the variable access of ``fmi/tcpm_core.h`` and the integrator of a step; the joint's
formulas are C that CasADi generates from the model's functions (``joint_gen.c``, written at
build time by :mod:`tcp_muscle.fmu_build.joint_fmu`)."""
