"""Known-answer tests: key expressions, liveliness tokens, QoS strings, the sample attachment and
RIHS01 type hashes against values published by rmw_zenoh (docs/design.md and
rmw_zenoh_cpp/src/detail/liveliness_utils.cpp, qos.cpp, attachment_helpers.cpp of its rolling
branch, the Jazzy layout), zenoh-plugin-ros2dds 1.x (ros2_utils.rs, liveliness_mgt.rs) and real
ROS 2 graphs (tests/ros_known.py)."""

from __future__ import annotations

import struct

import pytest
from ros_known import KNOWN_HASHES

from controller.service.ros import keys as K
from controller.service.ros.messages import TYPES, Messages
from controller.service.ros.transport import ATTACHMENT_BYTES, decode_attachment, encode_attachment

MSG = Messages()



@pytest.mark.parametrize("ros_type", sorted(KNOWN_HASHES))
def test_type_hash_known_answers(ros_type):
    assert MSG.type_hash(ros_type) == KNOWN_HASHES[ros_type]


def test_every_type_the_bridge_uses_has_a_known_answer():
    assert set(TYPES.values()) <= set(KNOWN_HASHES)


def test_rmw_topic_key_design_doc_examples():
    h = KNOWN_HASHES["std_msgs/msg/String"]
    # rmw_zenoh docs/design.md: chatter, and chatter in namespace /robot1
    assert K.rmw_topic_key(0, "/chatter", "std_msgs/msg/String", h) == \
        "0/chatter/std_msgs::msg::dds_::String_/" + h
    assert K.rmw_topic_key(0, "/robot1/chatter", "std_msgs/msg/String", h) == \
        "0/robot1/chatter/std_msgs::msg::dds_::String_/" + h


def test_rmw_joint_states_key_matches_a_captured_key():
    fq = K.fully_qualified("/", "joint_states")
    key = K.rmw_topic_key(0, fq, "sensor_msgs/msg/JointState", MSG.type_hash("sensor_msgs/msg/JointState"))
    assert key == ("0/joint_states/sensor_msgs::msg::dds_::JointState_/"
                   "RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e")
    assert K.rmw_topic_key(0, K.fully_qualified("/cdps", "joint_states"), "sensor_msgs/msg/JointState",
                           "H").startswith("0/cdps/joint_states/sensor_msgs::msg::dds_::JointState_/")


def test_rmw_liveliness_tokens_design_doc_examples():
    h = KNOWN_HASHES["std_msgs/msg/String"]
    zid = "aac3178e146ba6f1fc6e6a4085e77f21"
    # design.md: `listener` node and its subscription (domain 2 in the doc's example)
    assert K.rmw_node_token(2, zid, 0, "/", "listener") == f"@ros2_lv/2/{zid}/0/0/NN/%/%/listener"
    assert K.rmw_entity_token(2, zid, 0, 10, "MS", "/", "listener", "/chatter", "std_msgs/msg/String", h,
                              K.Qos(depth=10)) == \
        f"@ros2_lv/2/{zid}/0/10/MS/%/%/listener/%chatter/std_msgs::msg::dds_::String_/{h}/::,10:,:,:,,"
    # design.md: `talker`'s publisher, keep-last depth 7
    zid2 = "8b20917502ee955ac4476e0266340d5c"
    assert K.rmw_entity_token(2, zid2, 0, 10, "MP", "/", "talker", "/chatter", "std_msgs/msg/String", h,
                              K.Qos(depth=7)) == \
        f"@ros2_lv/2/{zid2}/0/10/MP/%/%/talker/%chatter/std_msgs::msg::dds_::String_/{h}/::,7:,:,:,,"


def test_rmw_qos_strings():
    assert K.rmw_qos(K.Qos(depth=42)) == "::,:,:,:,,"  # all rmw_zenoh defaults: every field empty
    assert K.rmw_qos(K.Qos(reliability=2, depth=5)) == "2::,5:,:,:,,"  # best effort (a captured /imu token)
    assert K.rmw_qos(K.Qos(durability=1, depth=1)) == ":1:,1:,:,:,,"  # transient local (captured /tf_static)


def test_namespaced_tokens_mangle_slashes():
    tok = K.rmw_entity_token(0, "z", 0, 1, "MP", "/cdps", "cdps_bridge", "/cdps/joint_states",
                             "sensor_msgs/msg/JointState", "H", K.Qos())
    assert tok == ("@ros2_lv/0/z/0/1/MP/%/%cdps/cdps_bridge/%cdps%joint_states/"
                   "sensor_msgs::msg::dds_::JointState_/H/::,10:,:,:,,")
    assert K.demangle("%cdps%joint_states") == "/cdps/joint_states"


def test_ros2dds_layout():
    # ros2_utils.rs ros2_name_to_key_expr: the name without its leading '/', after the bridge's
    # namespace when it has one; no type, no hash in the key
    assert K.ros2dds_topic_key("/cdps/joint_states") == "cdps/joint_states"
    assert K.ros2dds_topic_key("/chatter", "/bot1") == "bot1/chatter"
    # liveliness_mgt.rs qos_to_key_expr: "<keyless>:<rel>:<dur>:<hist>,<depth>[:<user data>]" in
    # cyclonedds' enum values (dds_public_qosdefs.h: BEST_EFFORT 0, RELIABLE 1; VOLATILE 0,
    # TRANSIENT_LOCAL 1; KEEP_LAST 0, KEEP_ALL 1), 'K' first for a keyed topic; its own test
    # vectors: ':1::' reliable, '::1:' transient local, ':::0,3' keep last 3
    assert K.ros2dds_qos(K.Qos(reliability=1, durability=2, history=1, depth=10)) == ":1:0:0,10"
    assert K.ros2dds_qos(K.Qos(reliability=2, durability=1, history=1, depth=3)) == ":0:1:0,3"
    assert K.ros2dds_qos(K.Qos(history=2, depth=1), keyless=False) == "K:1:0:1,1"
    # ros2_utils.rs insert_type_hash: USER_DATA "typehash=<hash>;" (Iron and later)
    assert K.ros2dds_qos(K.Qos(), type_hash="RIHS01_ab") == ":1:0:0,10:typehash=RIHS01_ab;"
    # liveliness_mgt.rs ke_liveliness_pub / _sub: "@/${zenoh_id}/@ros2_lv/MP|MS/${ke}/${typ}/${qos_ke}",
    # '/' escaped as '§' in the key and the type
    h = KNOWN_HASHES["sensor_msgs/msg/JointState"]
    assert K.ros2dds_entity_token("z", "MP", "cdps/joint_states", "sensor_msgs/msg/JointState", K.Qos(), h) == \
        f"@/z/@ros2_lv/MP/cdps\u00a7joint_states/sensor_msgs\u00a7msg\u00a7JointState/:1:0:0,10:typehash={h};"
    assert K.ros2dds_entity_token("z", "MS", "chatter", "std_msgs/msg/String", K.Qos()) == \
        "@/z/@ros2_lv/MS/chatter/std_msgs\u00a7msg\u00a7String/:1:0:0,10"
    with pytest.raises(K.KeyError_):
        K.ros2dds_entity_token("z", "SS", "x", "std_msgs/msg/String", K.Qos())


def test_rmw_attachment_layout_of_the_design_doc():
    """docs/design.md, Publishers: 8 bytes sequence number (int64 LE), 8 bytes source timestamp
    (ns since the UNIX epoch, int64 LE), 1 byte GID length (16), the 16 GID bytes. Oracle: those
    bytes packed by struct from the design doc's text, not by Zenoh's serializer."""
    gid = bytes(range(0xA0, 0xB0))
    want = struct.pack("<qqB16s", 7, 1_766_000_000_123_456_789, 16, gid)
    assert len(want) == ATTACHMENT_BYTES == 33
    assert encode_attachment(7, 1_766_000_000_123_456_789, gid) == want
    assert decode_attachment(want) == (7, 1_766_000_000_123_456_789, gid)
    big = struct.pack("<qqB16s", 2**40 + 3, -1, 16, b"\x00" * 16)
    assert encode_attachment(2**40 + 3, -1, b"\x00" * 16) == big


@pytest.mark.parametrize("bad", ["cdps", "/cdps/", "/1cdps", "/cd ps", "/a//b"])
def test_bad_namespaces_are_refused_naming_the_part(bad):
    with pytest.raises(K.KeyError_, match="namespace"):
        K.validate_namespace(bad)


def test_dds_type_name():
    assert K.dds_type_name("trajectory_msgs/msg/JointTrajectory") == "trajectory_msgs::msg::dds_::JointTrajectory_"
    with pytest.raises(K.KeyError_):
        K.dds_type_name("JointState")


def test_rmw_gid_is_xxh3_128_of_the_token_low_half_first():
    """liveliness_utils.cpp: gid = simplified_XXH3_128bits(liveliness token), memcpy low64 then
    high64 (little-endian host). Oracles: published XXH3-128 values, not the xxhash package:
    xxHash's own sanity table (cli/xsum_sanity_check.c, XSUM_XXH128_testdata: empty input, seed 0:
    low 0x6001C324468D497F, high 0x99AA06D3014798D8) and PHP's hash('xxh128', ...) (canonical
    form: high 64 bits first) of 'Symfony' and 'framework_17'."""
    assert K.rmw_gid("") == struct.pack("<QQ", 0x6001C324468D497F, 0x99AA06D3014798D8)
    for text, canonical in (("Symfony", "c0e5d7ae7e54d739641100ec43e5d6e6"),
                            ("framework_17", "3eae1805172d81287885e7c2c240684f")):
        hi, lo = int(canonical[:16], 16), int(canonical[16:], 16)
        assert K.rmw_gid(text) == struct.pack("<QQ", lo, hi), text
    a = K.rmw_entity_token(0, "ab12", 0, 10, "MP", "/cdps", "cdps_joint", "/cdps/joint_states",
                           "sensor_msgs/msg/JointState", "RIHS01_" + "0" * 64, K.Qos())
    assert len(K.rmw_gid(a)) == 16 and K.rmw_gid(a) != K.rmw_gid(a.replace("/10/", "/11/"))

