# Health of the bag recorder, published periodically.

std_msgs/Header header
string bag_path
string[] topics
uint64[] received                   # per topic, messages taken from DDS
uint64[] written                    # per topic, messages written to the bag
uint64[] lost                       # per topic, messages known lost (queue overflow or DDS sample lost events)
uint64 bytes_written
