"""The project's FMUs: their specifications, building them with pythonfmu, and
finding a component's FMU."""
