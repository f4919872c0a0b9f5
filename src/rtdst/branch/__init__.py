"""Stage 3 — the branch model: modal reduction of D and coupling through rigid-body modes."""
