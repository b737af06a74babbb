"""MCAP bag I/O in the rosbag2 layout: a writer for the recorder, a ROS-free reader for analysis.

Reading needs neither rclpy nor the message packages::

    from capsule_ros.bag import read_messages, summary
    for topic, t_ns, msg in read_messages('run.mcap', topics=['/capsule/pose']):
        ...
"""
from .reader import (BagMessage, BagSummary, NotMcapError, RawBagMessage, TopicSummary,
                     TruncatedBagWarning, read_messages, read_raw_messages, recover, summary)
from .qos import parse_qos_profiles_yaml, qos_for_offers, qos_profiles_yaml, qos_to_dict
from .schema import MessageDefinitionError, message_definition
from .writer import BagExistsError, BagWriter, SplitBagWriter, TopicInfo, split_paths

__all__ = ['BagMessage', 'BagSummary', 'NotMcapError', 'RawBagMessage', 'TopicSummary',
           'TruncatedBagWarning', 'read_messages', 'read_raw_messages', 'recover', 'summary',
           'parse_qos_profiles_yaml', 'qos_for_offers', 'qos_profiles_yaml', 'qos_to_dict',
           'MessageDefinitionError', 'message_definition',
           'BagExistsError', 'BagWriter', 'SplitBagWriter', 'TopicInfo', 'split_paths']
