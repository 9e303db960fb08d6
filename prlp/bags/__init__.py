"""Drive recordings: reading (rosbags AnyReader), sensors file, decoding, writing, ingest."""
