"""Model cores behind the FMI layer (``fmu_build/fmi/``): each implements ``tcpm_model.h``.

``cs_only_core.h`` is the part of the core interface (``fmi/tcpm_core.h``) that every
Co-Simulation-only core shares (the controllers' and the joint's): :data:`CS_ONLY_CORE`, staged
into those FMUs' sources next to the core's own C."""
from pathlib import Path

#: the shared part of the Co-Simulation-only cores (the controllers', the joint's)
CS_ONLY_CORE = Path(__file__).with_name("cs_only_core.h")
