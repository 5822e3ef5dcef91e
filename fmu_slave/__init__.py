"""FMI glue shared by the project's pythonfmu slaves (no model code: that is ``fmu_src``)."""
