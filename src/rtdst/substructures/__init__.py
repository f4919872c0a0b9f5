"""Stage 2 — substructures: soil D (FE), bearing platforms (rigid-body readout), buildings."""
