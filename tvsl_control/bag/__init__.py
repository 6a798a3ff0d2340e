"""rosbag2-compatible MCAP bags: writer, reader, message definitions, metadata.yaml.

A bag is a directory with ``<dirname>_0.mcap`` and ``metadata.yaml``, as rosbag2 (Jazzy,
storage ``mcap``) writes it, so ``ros2 bag info/play`` and independent readers (rosbags,
mcap + mcap-ros2-support) read it.

  writer.BagWriter(directory, *, overwrite=False, chunk_size=768 KiB, flush_period_s=1.0)
      .add_topic(name, type_name, offered_qos_profiles='')
      .write(topic, serialized_cdr, log_time_ns, publish_time_ns=None)
      .flush(), .finish()                       (context manager; finish is idempotent)
  reader.read_bag(directory) -> Bag             (also a crash-truncated bag, or one .mcap)
      .topics {name: TopicInfo}, .joint_states(), .float64_multi_array(), .clock(),
      .raw(topic), .records(topics) -> Record(topic, type, log_time_ns, data)
  reader.iter_records(directory, topics=None), reader.iter_windows(directory)
  mcap_file.McapFile                            (the record walk under read_bag / iter_windows)
  inflate.Inflater                              (chunks decompressed + CRC-checked into reused segments)
  definitions.message_definition(type_name) -> (encoding, full schema text)
  errors.BagError (a ValueError): every failure, with a one-line message.
"""
