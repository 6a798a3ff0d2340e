"""rosbag2-compatible MCAP bags: writer, reader, message definitions, metadata.yaml."""
