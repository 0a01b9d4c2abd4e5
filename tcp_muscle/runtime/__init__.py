"""Running the muscle (layer 2): the FMU plant driver (:mod:`.plant`), the library stand-in
plant (:mod:`.library_plant`), the FMU build cache (:mod:`.cache`) and the parameter set of a
run (:mod:`.params`)."""

from .params import load_params

__all__ = ["load_params"]
