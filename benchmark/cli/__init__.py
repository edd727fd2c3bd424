"""The ``rsbench`` command line, the roof of the layers: it dispatches each subcommand to the
harness or a study and imports that part only when the subcommand runs."""
