# What a robot sends in one exchange round of one step, published on its own topic
# /robot_<id>/embedding when the agents run with embedding_transport:=topic: its CNN
# embedding (round 0, the only round of GAT-GS/GAT-G), or the GNN baseline's round-r
# message.  Published once per step and round, and only when a neighbour asked for it
# over the feature service (the request-reply selection of paper section 4.4.1); the
# askers take it from the topic.  With a fleet key, an HMAC-SHA256 over the fields above
# the signature (empty without one).
string episode_id
uint32 step
uint32 robot_id
uint8 exchange_round
float32[] features
uint8[] signature
