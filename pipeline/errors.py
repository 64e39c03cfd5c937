"""User-facing errors: the command line prints them as one line and exits with status 2."""


class UserError(Exception):
    """Bad input from the user (file, rig, option): one clear line, exit status 2."""
