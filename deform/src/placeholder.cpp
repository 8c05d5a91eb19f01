// Removed once deform has sources.
