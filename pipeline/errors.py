"""User-facing errors: the command line prints them as one line and exits with status 2."""

import re

#: characters a recording's strings (topic names, metadata) must not send to a terminal raw:
#: C0/C1 controls (escape sequences) and the bidirectional overrides
_UNPRINTABLE = re.compile("[\x00-\x1f\x7f-\x9f\u200e\u200f\u202a-\u202e\u2066-\u2069]")


class UserError(Exception):
    """Bad input from the user (file, rig, option): one clear line, exit status 2."""


def printable(text: str) -> str:
    """``text`` with control characters shown escaped (``\\x1b``), safe to print on a terminal."""
    return _UNPRINTABLE.sub(lambda m: m.group().encode("unicode_escape").decode("ascii"), text)
