"""Point-to-point planning on the difference-flat discrete model."""
