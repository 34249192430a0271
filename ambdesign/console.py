"""What the ``amb`` command prints: progress lines (``--quiet`` silences them) and library
warnings, summarised as one line each (``--verbose`` shows them in full)."""

from __future__ import annotations

import sys
import warnings

#: 0 quiet, 1 normal, 2 verbose
VERBOSITY = 1
_SEEN: set = set()


def quiet() -> bool:
    return VERBOSITY == 0


#: longest summary line of a warning (characters)
MAX_WARNING = 200


def _one_line(message, category, filename, lineno, file=None, line=None):
    """warnings.showwarning: the message as one line (its wrapped lines joined, cut to
    :data:`MAX_WARNING` characters), once per distinct message: slycot's notes on reduction
    orders, wrapped over five lines mid-sentence, become one readable line each."""
    text = str(message).replace(f"{category.__module__}.{category.__name__}:", "")
    first = " ".join(text.split()) or category.__name__
    if len(first) > MAX_WARNING:
        first = first[: MAX_WARNING - 3].rstrip() + "..."
    key = (category.__name__, first)
    if key in _SEEN:
        return
    _SEEN.add(key)
    print(f"  warning ({category.__name__}): {first}", file=sys.stderr)


def configure(verbosity: int):
    """Set the verbosity for the rest of the process and how warnings are shown."""
    global VERBOSITY
    VERBOSITY = verbosity
    if verbosity == 0:
        warnings.simplefilter("ignore")
    elif verbosity == 1:
        warnings.showwarning = _one_line
