"""monopose's front end: the Typer app, configuration, artifact schema and runner."""
