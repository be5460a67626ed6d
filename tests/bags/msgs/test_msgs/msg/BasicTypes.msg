# test_msgs/msg/BasicTypes from ros2/test_interface_files (Apache-2.0), as the rosbag2 cdr_test bags use it.
bool bool_value
byte byte_value
char char_value
float32 float32_value
float64 float64_value
int8 int8_value
uint8 uint8_value
int16 int16_value
uint16 uint16_value
int32 int32_value
uint32 uint32_value
int64 int64_value
uint64 uint64_value
