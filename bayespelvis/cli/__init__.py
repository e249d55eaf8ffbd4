"""The ``bayespelvis`` command line: one module per subcommand, ``main`` in :mod:`bayespelvis.cli.main`."""
