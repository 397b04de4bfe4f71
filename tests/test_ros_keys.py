"""Known-answer tests: key expressions, liveliness tokens, QoS strings and RIHS01 type hashes
against values published by rmw_zenoh, zenoh-plugin-ros2dds and real ROS 2 graphs."""

from __future__ import annotations

import pytest

from controller.service.ros import keys as K
from controller.service.ros.messages import TYPES, Messages

MSG = Messages()

# RIHS01 hashes (REP 2011) published elsewhere, never computed by the code under test:
KNOWN_HASHES = {
    # rmw_zenoh docs/design.md, "Topic and Service name mapping": the chatter example key
    "std_msgs/msg/String": "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18",
    # a capture of a real rmw_zenoh (Jazzy) graph: key 0/joint_states/sensor_msgs::msg::dds_::JointState_/...
    "sensor_msgs/msg/JointState": "RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e",
    # `ros2 topic info -v` of a Jazzy arm controller's subscription ("Topic type hash:")
    "trajectory_msgs/msg/JointTrajectory": "RIHS01_179b33eba59d676f6d967ac71fe35e7ca2f64b2f3928f4a018cec115e213796e",
    # captured from a Jazzy graph (several independent client libraries list the same value)
    "diagnostic_msgs/msg/DiagnosticArray": "RIHS01_5a8a36efb05fb25070fa0fb3810290c0e6cd4862b54a8fb975a1ee8dc55a333e",
    # the type description in rosidl's own tests / client libraries' known-hash tables
    "std_msgs/msg/Empty": "RIHS01_20b625256f32d5dbc0d04fee44f43c41e51c70d3502f84b4a08e7a9c26a96312",
}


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
    # zenoh-plugin-ros2dds: the topic is its name without the leading '/', no type in the key
    assert K.ros2dds_topic_key("/cdps/joint_states") == "cdps/joint_states"
    assert K.ros2dds_topic_key("/chatter", "/bot1") == "bot1/chatter"
    # liveliness_mgt.rs: '@ros2_lv/<zid>/MP/<ke>/<type>/<qos>', '/' escaped as '§'; its test
    # vectors give ':::' for default QoS and ':1::' for reliable
    assert K.ros2dds_qos(K.Qos(reliability=1, durability=2, history=1, depth=10)) == ":1:0:0,10"
    assert K.ros2dds_entity_token("z", "MP", "cdps/joint_states", "sensor_msgs/msg/JointState", K.Qos()) == \
        "@ros2_lv/z/MP/cdps\u00a7joint_states/sensor_msgs\u00a7msg\u00a7JointState/:1:0:0,10"


@pytest.mark.parametrize("bad", ["cdps", "/cdps/", "/1cdps", "/cd ps", "/a//b"])
def test_bad_namespaces_are_refused_naming_the_part(bad):
    with pytest.raises(K.KeyError_, match="namespace"):
        K.validate_namespace(bad)


def test_dds_type_name():
    assert K.dds_type_name("trajectory_msgs/msg/JointTrajectory") == "trajectory_msgs::msg::dds_::JointTrajectory_"
    with pytest.raises(K.KeyError_):
        K.dds_type_name("JointState")
