"""The ``collapse`` command line (typer + rich): thin commands over one core call each."""
