# olfaction_msgs/msg/Anemometer: MAPIRlab's anemometer message, field for field (see
# GasSensor.msg). Comments here are ours.
std_msgs/Header header

string sensor_label
float32 wind_speed
float32 wind_direction
