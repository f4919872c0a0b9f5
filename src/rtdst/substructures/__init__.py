"""Stage 2 — substructures: soil D (FE), bearing platforms (rigid-body readout), buildings."""

from rtdst.substructures.building import ShearBuilding, build_building
from rtdst.substructures.platform import platform_readout
from rtdst.substructures.soil import build_soil
from rtdst.substructures.soil_fe import SoilFE

__all__ = ["ShearBuilding", "SoilFE", "build_building", "build_soil", "platform_readout"]
