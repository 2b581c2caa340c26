"""FMI layer: pythonfmu slave base, FMU build with modelDescription completion, bundling (DESIGN.md §5).

Import the modules themselves (``fracimp_fmu.fmi.build``, ``fracimp_fmu.fmi.slave``): this file imports
nothing, so that an FMU bundles only the runtime modules it needs.
"""
