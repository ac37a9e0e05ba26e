"""Analysis of recordings (never imports the engine): figures now, metrics and stats later."""
