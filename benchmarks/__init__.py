"""The project's benchmarks: each module's ``run()`` returns rows measured against an in-run
baseline; :mod:`.suite` runs them all (``tcp-muscle bench``)."""
