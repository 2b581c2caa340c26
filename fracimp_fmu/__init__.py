"""fracimp-fmu: fractional-order impedance control and force-sensor-less power assist as FMI 2.0 FMUs."""

__version__ = "0.1.0"
