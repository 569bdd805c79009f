"""cycomatch: dense, cycle-consistent correspondences between 3D triangle meshes.

numpy in and out; every computation is the Rust library's, through the same content-addressed
store (``.cycomatch-cache``) as the ``cycomatch`` command line, so a result computed here is a
cache hit there and the other way round.

Direction convention: a point map from A to B (``p2p``, ``SOURCE-to-TARGET``) holds, for each
vertex of A, its vertex of B. pyFM's ``p2p_21`` holds, for each vertex of mesh2, a vertex of
mesh1: our A->B map is pyFM's ``p2p_21`` with mesh1 = B and mesh2 = A. Our functional map C
(k_A x k_B, ``Phi_A @ C ~ Phi_B[p2p]``) is pyFM's ``FM_12`` for the same meshes: it carries the
spectral coefficients of a function on B to A.

Main entry points: ``Mesh``, ``match``, ``Pipeline``, ``geodesic_error``.
"""

from ._errors import CycomatchError, MissingFileError, FormatError, MeshError, ConfigError
from ._cycomatch import Mesh, Eigenbasis, MatchResult, Pipeline, geodesic_error, __version__
from ._cycomatch import match

__all__ = [
    "match",
    "MatchResult",
    "Pipeline",
    "Mesh",
    "Eigenbasis",
    "geodesic_error",
    "CycomatchError",
    "MissingFileError",
    "FormatError",
    "MeshError",
    "ConfigError",
    "__version__",
]
