"""The application layer: options, the commands that wire the stages together, batch runs and
the command line. The only code that imports every stage."""
