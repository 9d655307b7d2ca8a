"""Facts of the FMI standard, and of the C our FMUs are made of, that several engines need (the
FMU builder, the co-simulation master, the monitor's FMU export).

Kept at the bottom of the package so that the engines agree without importing each other.
"""

PLATFORM_FOLDERS: dict[int, str] = {2: "linux64", 3: "x86_64-linux"}
"""``binaries/<folder>/`` of a 64-bit Linux binary by FMI major version (FMI 2.0 section 2.4,
FMI 3.0 section 2.5.1.4)."""

_KEYWORD_TEXT = (
    "auto break case char const continue default do double else enum extern float for goto if inline int long "
    "register restrict return short signed sizeof static struct switch typedef union unsigned void volatile while "
    "_Bool _Complex _Imaginary bool true false"
)
C_KEYWORDS = frozenset(_KEYWORD_TEXT.split(" "))
"""C99 keywords (and stdbool's names): never the name of a variable, which becomes a field of a
C struct in the generated FMU code."""
