"""Scenarios: the TOML files shipped beside this module, their reader, presets."""
