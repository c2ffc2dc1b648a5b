"""Errors of the message conventions, importable without rclpy."""


class MessageError(ValueError):
    """A received message is malformed; it must be dropped."""


class Unauthenticated(MessageError):
    """A received message does not carry the run's tag (el_msgs_shim.auth); it must be refused."""
