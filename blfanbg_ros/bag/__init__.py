"""rosbag2-compatible MCAP bags: write, read, recover (no rclpy import).

A bag is a rosbag2 directory, exactly what ``ros2 bag record -s mcap`` on
Jazzy leaves behind, so ``ros2 bag play``/``info``, Foxglove, ``rosbags`` and
the ``mcap`` tools open it::

    DIR/metadata.yaml     rosbag2_bagfile_information, version 9
    DIR/<name>_0.mcap     profile ros2; schemas pkg/msg/Type in ros2msg with
                          the full concatenated definition; channels in cdr
                          with offered_qos_profiles and topic_type_hash; a
                          ``rosbag2`` metadata record (serialized_metadata);
                          our run manifest as the ``blfanbg_manifest``
                          metadata record; chunked, indexed, with statistics
                          and a summary.

:class:`BagWriter` writes one.  It never raises into its caller once open: a
failing write (a full disk) marks the writer failed, reports once through
``on_error`` and drops what follows, so a recorder cannot stall a control
loop.  Opening an unusable directory raises :class:`BagError` with the reason.

Schema and channel records go to the file at once (not into a chunk) and each
chunk is flushed to the OS as soon as it closes, so a process killed with
SIGKILL leaves a file whose complete chunks :func:`recover` turns back into an
indexed bag: at most the chunk being filled is lost.

CDR here is exact: padding only where the next element needs alignment, zero
padding bytes, no trailing bytes.  (``rclpy.serialization.serialize_message``
returns Fast CDR's size *estimate* as the length, which for a message ending in
empty float64 arrays leaves up to 8 trailing bytes of uninitialised memory;
``rosbags`` rejects that, see :func:`cdr_end`.)

The package is split by job; this module re-exports the public API so
``from blfanbg_ros import bag as B`` and ``B.<name>`` keep working:

    errors      BagError, BagDamagedError, OutputPathError, MessageTypeError (the bottom module)
    integrity   check_file, check_bag: every byte of a bag checked (magic, CRCs, counts)
    outputs     safe output names and paths for commands that read bags
    qos         offered QoS profiles (rosbag2 v9 form)
    msgdefs     message definitions (schemas) and type hashes; the types replay may import
    cdr         CDR encode, batch encode, parse, trim, decode
    manifest    the blfanbg_manifest record and the parameter hash
    metadata    metadata.yaml (rosbag2_bagfile_information)
    writer      BagWriter, ThreadedBagWriter
    reader      files, raw and decoded messages, manifest, result_from_bag
    info        bag_info, format_info (``ros2 bag info``)
    recovery    recover: an unfinished or damaged MCAP rebuilt (front to back, or through its index)
    offline     write_result_bag: a SimResult as the bag a ROS run records
"""

from __future__ import annotations

from blfanbg_ros import __version__
from blfanbg_ros.bag.cdr import (_STAMPED, CdrBuilder, CdrTrimmer, cdr_end, encode_clock, encode_float64_multi_array,
                                 command_step_of, encode_joint_state, frame_id_of, stamp_ns_of)
from blfanbg_ros.bag.errors import BagDamagedError, BagError, MessageTypeError, OutputPathError
from blfanbg_ros.bag.info import bag_info, format_info
from blfanbg_ros.bag.integrity import FileCheck, check_bag, check_file
from blfanbg_ros.bag.manifest import (CUSTOM_DATA_NAME, MANIFEST_NAME, build_manifest, canonical_json,
                                      manifest_custom_data, params_hash)
from blfanbg_ros.bag.metadata import (METADATA_VERSION, ROS_DISTRO, bag_metadata, read_metadata_yaml,
                                      write_metadata_yaml)
from blfanbg_ros.bag.msgdefs import (REPLAY_PACKAGES, _msg_text, check_replay_types, message_definition,
                                     replayable_type, share_dirs, type_description_hash)
from blfanbg_ros.bag.outputs import confined_path, safe_name
from blfanbg_ros.bag.offline import manifest_for, result_messages, write_result_bag
from blfanbg_ros.bag.qos import INFINITE, default_offered_qos, qos_from_rclpy, qos_profile
from blfanbg_ros.bag.reader import (find_mcap_files, iter_in_log_time_order, iter_raw, read_bag,
                                    read_manifest, result_from_bag, verify_bag)
from blfanbg_ros.bag.recovery import RecoverReport, recover
from blfanbg_ros.bag.writer import (COMPRESSIONS, DEFAULT_CHUNK_SIZE, LIBRARY, MCAP_MAGIC, BagWriter,
                                    ThreadedBagWriter)

# Not in __all__, but reached as B.<name> from outside the bag layer, so kept importable here:
# __version__ and _STAMPED (ros/recorder_node.py), _msg_text (test/bag/test_msgdefs.py).

__all__ = [
    # errors
    "BagError", "BagDamagedError", "OutputPathError", "MessageTypeError",
    # qos
    "INFINITE", "qos_profile", "default_offered_qos", "qos_from_rclpy",
    # msgdefs
    "share_dirs", "message_definition", "type_description_hash", "REPLAY_PACKAGES", "replayable_type",
    "check_replay_types",
    # integrity
    "FileCheck", "check_file", "check_bag",
    # outputs
    "safe_name", "confined_path",
    # cdr
    "CdrBuilder", "encode_joint_state", "encode_clock", "encode_float64_multi_array", "cdr_end", "CdrTrimmer",
    "stamp_ns_of", "command_step_of", "frame_id_of",
    # manifest
    "MANIFEST_NAME", "CUSTOM_DATA_NAME", "canonical_json", "params_hash", "build_manifest", "manifest_custom_data",
    # metadata
    "ROS_DISTRO", "METADATA_VERSION", "bag_metadata", "write_metadata_yaml", "read_metadata_yaml",
    # writer
    "MCAP_MAGIC", "LIBRARY", "DEFAULT_CHUNK_SIZE", "COMPRESSIONS", "BagWriter", "ThreadedBagWriter",
    # reader
    "find_mcap_files", "read_manifest", "iter_raw", "read_bag", "result_from_bag", "verify_bag",
    "iter_in_log_time_order",
    # info
    "bag_info", "format_info",
    # recovery
    "RecoverReport", "recover",
    # offline
    "result_messages", "manifest_for", "write_result_bag",
]
