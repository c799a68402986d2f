"""The ``gatgs`` command-line tool: one module per subcommand."""
