"""User-facing errors: the CLI prints them as one line and exits with code 2."""


class UserError(Exception):
    """Bad input from the user (CLI, scenario file, --set value, network file, output folder).

    The message must name the bad value, what is allowed and where it came from.
    """


class SumoError(Exception):
    """SUMO itself failed (reported with SUMO's own message; exit code 1)."""


class Interrupted(Exception):
    """A run stopped by SIGTERM (SIGINT raises KeyboardInterrupt); outputs are kept."""
