"""Facts of the FMI standard that both the FMU builder and the co-simulation master need.

Kept at the bottom of the package so that the two engines agree without importing each other.
"""

PLATFORM_FOLDERS: dict[int, str] = {2: "linux64", 3: "x86_64-linux"}
"""``binaries/<folder>/`` of a 64-bit Linux binary by FMI major version (FMI 2.0 section 2.4,
FMI 3.0 section 2.5.1.4)."""
