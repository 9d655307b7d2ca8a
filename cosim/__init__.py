"""Fixed-step co-simulation of FMUs over fmpy, and the build of our own vehicle FMUs."""
