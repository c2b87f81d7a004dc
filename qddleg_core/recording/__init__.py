"""rosbag2 recording over the ``rosbags`` library (no rclpy): writer thread, splits, recovery.

* :class:`BagRecorder` -- records raw CDR messages into MCAP (default) or sqlite3 bags with
  rosbag2 version 9 metadata and embedded message definitions.
* :func:`recover_bag` -- makes a recording killed mid-write, or a bag with a cut file, readable
  again.
* :func:`message_definition` -- the definition text and RIHS01 hash stored per topic.
"""

from qddleg_core.recording.bag import (
    PARTIAL_PREFIX,
    ROSBAG2_VERSION,
    STORAGES,
    BagRecorder,
    RecorderStats,
    RecordingError,
    TopicSpec,
    bag_name,
    check_writable,
)
from qddleg_core.recording.metadata import compose_metadata, read_metadata, write_metadata
from qddleg_core.recording.recover import (
    RecoveryResult,
    Salvage,
    needs_recovery,
    recover_bag,
    salvage_mcap,
    salvage_sqlite3,
    storage_file_complete,
)
from qddleg_core.recording.types import MessageDefinition, message_definition, typestore_for

__all__ = [
    "PARTIAL_PREFIX",
    "ROSBAG2_VERSION",
    "STORAGES",
    "BagRecorder",
    "MessageDefinition",
    "RecorderStats",
    "RecordingError",
    "RecoveryResult",
    "Salvage",
    "TopicSpec",
    "bag_name",
    "check_writable",
    "compose_metadata",
    "message_definition",
    "needs_recovery",
    "read_metadata",
    "recover_bag",
    "salvage_mcap",
    "salvage_sqlite3",
    "storage_file_complete",
    "typestore_for",
    "write_metadata",
]
