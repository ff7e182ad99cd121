"""
rosbag2-compatible MCAP bags: schemas, writer, reader, recovery, CLI (no ROS imports).

Bytes in, bytes out: messages are CDR-serialized by the caller (``rclpy.serialization`` or
a raw subscription), so this package runs in a plain Python process.
"""


class BagError(Exception):
    """A bag cannot be written, read or recovered; the message names the problem."""
