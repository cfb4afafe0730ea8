# Health of the bag recorder, published periodically.

std_msgs/Header header
string bag_path
string[] topics
uint64[] received                   # per topic, messages taken from DDS
uint64[] written                    # per topic, messages written to the bag
uint64[] lost                       # per topic, messages known lost (queue overflow or DDS sample lost events)
uint64 bytes_written

# Gaps (affine_nh_bag.gaps): a topic that was arriving regularly went silent for longer than
# max(gap_min, 10 of its typical intervals), judged by the message stamps (a partition, a
# publisher that died). One entry per gap found so far, in order; the bag holds no message of
# that topic between start and end.
string[] gap_topics
builtin_interfaces/Time[] gap_starts       # stamp of the topic's last message before the gap
builtin_interfaces/Time[] gap_ends         # stamp of its first message after the gap
