# transport: filled in by its module (see DESIGN.md).
