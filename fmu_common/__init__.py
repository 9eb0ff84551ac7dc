"""What every FMU of the project shares (README.md here): the slave base and the models' common
part, shipped into each FMU under its own prefix, and the FMU-side FMI layer, the C front-end
(``fmu_frontend.c`` with its fast path ``fmu_fastpath.h``) that ``fmu_frontend.py`` builds
into each FMU."""
