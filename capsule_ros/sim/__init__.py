"""ROS-free runtime of the nodes: the engine, the wave schedule, pacing, the controller rule, the names.

Everything here is unit-testable without DDS; ``capsule_ros.nodes`` wires it to ROS.
"""
