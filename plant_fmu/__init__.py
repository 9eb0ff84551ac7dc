"""ExoPlant's sources as a package: ``from plant_fmu import exoplant_model`` in the master
process. Inside the FMU the same file is the top-level module ``exoplant_model`` (pythonfmu
imports it from the FMU's resources), a name the package-qualified one never collides with."""
