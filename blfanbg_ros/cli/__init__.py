"""The ``blfanbg`` command line: one module per subcommand."""
