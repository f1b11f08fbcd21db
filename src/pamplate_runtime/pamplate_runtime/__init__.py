"""What every pamplate node shares: start-up, scheduling and spinning (``node_runtime``),
parameters declared from dataclasses and YAML (``parameters``), and the frozen
configuration helpers they build on (``config``, no ROS)."""
