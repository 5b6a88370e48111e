std_msgs/Header header
Vector v
