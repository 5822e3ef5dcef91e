"""The project's FMUs: their specifications, building them with pythonfmu, the native loader
that lets hosts with no Python load them, and finding a component's FMU."""
