# Standard diagnostic_msgs/KeyValue.
string key
string value
