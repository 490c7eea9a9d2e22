"""Co-simulation master, fault injection and command-line tools over the built FMUs."""
