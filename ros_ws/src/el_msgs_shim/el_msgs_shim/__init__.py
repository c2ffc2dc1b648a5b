"""Topic names, QoS profiles and validated encode/decode of the EL network messages."""
