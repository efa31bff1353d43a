"""The rotorlink exception tree: every error the package raises on purpose
derives from RotorlinkError, so a CLI can turn any of them into one line."""


class RotorlinkError(Exception):
    """Root of every error rotorlink raises on purpose."""
