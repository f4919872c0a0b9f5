"""Commented templates of a system whose soil comes from outside (``rtdst init --soil``,
design §2.1.1): the paper's system with its ``[soil]`` section and platforms rewritten."""

from __future__ import annotations

from importlib import resources

_SOIL = {
    "matrices": '''[soil]
kind = "matrices"                 # the soil's matrices from another program (ANSYS HBMAT,
                                  # Abaqus *MATRIX GENERATE, OpenSees, rtdst modes --export)
dimension = 2                     # 2 = plane strain (nodes: x, z), 3 = solid (x, y, z); z up
width = 15.0                      # thickness of a 2-D model, m (the 3-D model's own in 3-D)

[soil.matrices]
# SI units: N/m, kg, N s/m. Matrix Market (.mtx) or Harwell-Boeing (.hb, .rb, .rsa); paths
# relative to this file. Only the symmetric part is read; a non-symmetric file is refused.
stiffness = "soil_stiffness.mtx"  # K with the boundary's springs, if any
mass = "soil_mass.mtx"            # M (lumped or consistent)
damping = "soil_damping.mtx"      # optional: C of the boundary's dashpots, added to the
                                  # Rayleigh damping below (ratio = 0: this is all of it)
nodes = "soil_nodes.csv"          # CSV: node,x,z (2-D) or node,x,y,z (3-D), m
dofs = "soil_dofs.csv"            # CSV: node,direction (row i = matrix row i), or
                                  # equation,node,direction (1-based; tied sides share one)
# fixed = { box = [-1.0, 31.0, 0.0, 0.0] }   # nodes whose DOFs are still in the matrices and
                                  # are to be removed: here every node at z = 0 (the base)

[soil.damping]
ratio = 0.05                      # Rayleigh damping ratio of the soil
frequencies = []                  # [] = first and highest retained soil mode
''',
    "mesh": '''[soil]
kind = "mesh"                     # a mesh: gmsh .msh or any format meshio reads
dimension = 2                     # 2 = plane strain quad4/tri3 in the x-y plane, y up;
                                  # 3 = hex8/tet4 (x, y, z), z up
width = 15.0                      # thickness of a 2-D model, m
mass = "lumped"                   # or "consistent"

[soil.mesh]
file = "site.msh"                 # path relative to this file
# every element's physical group named here, with its material (SI: Pa, kg/m3)
materials.clay = { youngs_modulus = 2.1e8, density = 1730.0, poisson_ratio = 0.3 }
materials.sand = { youngs_modulus = 3.6e8, density = 1950.0, poisson_ratio = 0.3 }
materials.P1 = { youngs_modulus = 3.5e10, density = 2650.0, poisson_ratio = 0.2 }
materials.P2 = { youngs_modulus = 3.5e10, density = 2650.0, poisson_ratio = 0.2 }
# boundary lines (2-D) or faces (3-D) by physical group: free, fixed, tied, viscous or
# viscoelastic (design 2.1); faces not named are free (the surface)
boundaries = { bottom = "fixed", left = "viscoelastic", right = "viscoelastic" }

[soil.damping]
ratio = 0.05                      # Rayleigh damping ratio of the soil
frequencies = []                  # [] = first and highest retained soil mode
''',
    "modes": '''[soil]
kind = "modes"                    # the soil as modes alone, from a modal analysis elsewhere
dimension = 2

[soil.modes]
# NetCDF (.nc) or NumPy (.npz), path relative to this file (rtdst modes --export modes.nc
# writes one). Modes mass-normalised (phi' M phi = I); variables over mode (m kept modes):
#   frequency (Hz); damping (mode x mode, phi' C phi) or damping_ratio;
#   platform_names; readout (platform x [u, phi] x mode, T_j phi) or the shapes at the
#     platforms' top nodes: platform_node_platform, platform_node_x, platform_node_ux,
#     platform_node_uz (node x mode);
#   load_x, load_mass (load node x mode: rows of M phi at the nodes' x DOFs) or
#     participation_factor (phi' M r_x: a uniform soil load only);
#   optional is_static (1 for a static-correction vector), total_mass (kg).
file = "modes.nc"

[soil.damping]
ratio = 0.05                      # used only by `rtdst simulate --full-order` of other kinds
''',
}

_PLATFORMS = '''# Platforms: x is the centre along the excitation (the travelling wave); the nodes
# are given by number (nodes = [12, 13, 14]) or by a box around them ([x_min, x_max, z_min,
# z_max] in 2-D, [x_min, x_max, y_min, y_max, z_min, z_max] in 3-D). Their top nodes, which
# must lie at the surface, give the platform's translation and rocking (paper Eq. 4-6).
[[platforms]]
name = "P1"
x = 12.0
nodes = { box = [10.9, 13.1, 14.6, 15.0] }

[[platforms]]
name = "P2"
x = 18.0
nodes = { box = [16.9, 19.1, 14.6, 15.0] }

'''

_MESH_PLATFORMS = '''# Platforms: x is the centre along the excitation (the travelling wave); the
# nodes are a physical group of the mesh (or nodes = [...], box = [...]). Their top nodes, which
# must lie at the surface, give the platform's translation and rocking (paper Eq. 4-6);
# thickness places the centre the viscoelastic boundary's R is measured from.
[[platforms]]
name = "P1"
x = 12.0
thickness = 0.4
nodes = { group = "P1" }

[[platforms]]
name = "P2"
x = 18.0
thickness = 0.4
nodes = { group = "P2" }

'''

KINDS = tuple(_SOIL)


def soil_template(kind: str) -> str:
    """The paper's system (buildings, motion, test) with a ``kind`` soil from outside."""
    if kind not in _SOIL:
        raise ValueError(f"no template for soil kind {kind!r} (known: {', '.join(_SOIL)})")
    text = resources.files("rtdst.config").joinpath("paper.toml").read_text(encoding="utf-8")
    head, rest = text.split("[soil]\n", 1)
    _, rest = rest.split("[reduction]\n", 1)
    reduction, rest = rest.split("# [paper] 2.2 x 2.2", 1)
    _, buildings = rest.split("# Buildings:", 1)
    platforms = _MESH_PLATFORMS if kind == "mesh" else _PLATFORMS if kind != "modes" else (
        "# Platforms: named as in the modes file; x is the centre along the excitation.\n"
        '[[platforms]]\nname = "P1"\nx = 12.0\n\n[[platforms]]\nname = "P2"\nx = 18.0\n\n')
    title = head.replace('title = "He & Jiang soil-adjacent-structure system (paper)"',
                         f'title = "the paper\'s buildings on a soil imported as {kind}"')
    return (f"{title}{_SOIL[kind]}\n[reduction]\n{reduction}{platforms}# Buildings:"
            f"{buildings}")
