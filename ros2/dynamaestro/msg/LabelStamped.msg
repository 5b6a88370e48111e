std_msgs/Header header
string[] label
