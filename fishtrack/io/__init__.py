"""All file input and output. No other package module opens files."""
