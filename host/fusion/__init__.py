"""Per-wheel Kalman fusion of IR and delayed vision sinkage (host/fusion/README.md).

Import from the modules (`host.fusion.filter`, `.replay`, `.vision_gap`, ...): nothing imports names from
the package, and importing one module leaves the others and their dependencies (filterpy, scipy) unloaded.
"""
