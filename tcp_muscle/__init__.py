"""tcp-muscle: hierarchical twisted-and-coiled polymer muscle model, FMU and controllers."""

__version__ = "0.1.0"
