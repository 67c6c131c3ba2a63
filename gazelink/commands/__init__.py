"""The `gazelink` command line: one module per command, each a thin `main(argv)` that parses
options, builds a config and runs a library object. `common` holds what they share."""
