"""The project's FMI layer: one state machine per FMI version (``fmi3.c``, ``fmi2.c``), the
variable access shared by both (``tcpm_core.h``: ``tcpm_common.c`` for every core,
``tcpm_core.c`` for the muscle's) and the model description (:mod:`.description`). A model core
(``fmu_build/cores/``) implements ``tcpm_model.h`` behind it; the controller core
(``cores/controller/``) implements the variable access of ``tcpm_core.h`` itself.
:mod:`tcp_muscle.fmu_build.core_build` compiles the layer with one core into an FMU. See
``docs/fmu-backends.md``.
"""
