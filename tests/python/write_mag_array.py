#!/usr/bin/env python3
"""Write a magnetometer array as std_msgs/Float32MultiArray with the
`mcap-ros2-support` package's own CDR encoder (tests/interop.rs): two sensors,
(20, 0, -44) and (21, 1, -43) µT, 10 messages at 100 Hz, with a two-dimension
layout and a data offset of 3 (three leading values that are not readings)."""

import sys

from mcap_ros2.writer import Writer

SCHEMA = (
    "MultiArrayLayout layout\nfloat32[] data\n"
    + "=" * 80 + "\nMSG: std_msgs/MultiArrayLayout\n"
    "MultiArrayDimension[] dim\nuint32 data_offset\n"
    + "=" * 80 + "\nMSG: std_msgs/MultiArrayDimension\n"
    "string label\nuint32 size\nuint32 stride\n"
)

with open(sys.argv[1], "wb") as f:
    w = Writer(f)
    schema = w.register_msgdef("std_msgs/msg/Float32MultiArray", SCHEMA)
    for k in range(10):
        message = {
            "layout": {
                "dim": [
                    {"label": "sensor", "size": 2, "stride": 6},
                    {"label": "axis", "size": 3, "stride": 3},
                ],
                "data_offset": 3,
            },
            "data": [9.0, 9.0, 9.0, 20.0, 0.0, -44.0, 21.0, 1.0, -43.0],
        }
        w.write_message("/mag_array", schema, message, log_time=(k + 1) * 10_000_000)
    w.finish()
