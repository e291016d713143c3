"""Video input and output: the only code that opens videos and image sequences."""
