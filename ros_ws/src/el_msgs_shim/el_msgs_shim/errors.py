"""Errors of the message conventions, importable without rclpy."""


class MessageError(ValueError):
    """A received message is malformed; it must be dropped."""
