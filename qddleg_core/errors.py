"""Exceptions shared by the core models."""


class ConfigError(ValueError):
    """A configuration or input value is invalid.

    Attributes:
        field: Dotted name of the offending field (e.g. ``"leg.body_mass_kg"``).
        reason: Human-readable reason.
    """

    def __init__(self, field: str, reason: str) -> None:
        super().__init__(f"{field}: {reason}")
        self.field = field
        self.reason = reason


class CommandError(ValueError):
    """A drive command or setpoint trajectory cannot be applied (shape, order, values)."""
