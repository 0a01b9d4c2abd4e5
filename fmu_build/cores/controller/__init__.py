"""The controller core of the FMI layer: a sampled controller (the PID of
:mod:`tcp_muscle.controllers.pid`) in C, behind the same FMI 3.0 and FMI 2.0 layers as the
muscle's cores, Co-Simulation only. ``ctrl_core.c`` implements the variable access of
``fmi/tcpm_core.h`` (the layer's ``tcpm_common.c`` does the rest); its formulas come from C that
CasADi generates from the Python controller's functions (``ctrl_gen.c``, written at build time
by :mod:`tcp_muscle.controllers.controller_fmu`)."""
