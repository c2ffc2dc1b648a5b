"""The run live in Foxglove: a bridge node serving the arms, errors, graphs and events over the
Foxglove WebSocket protocol (:mod:`el_foxglove.bridge_node`), and the layout that opens both the
live run and a recorded bag (:mod:`el_foxglove.layout`)."""
