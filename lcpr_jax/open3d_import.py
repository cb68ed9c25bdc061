"""Open3D, imported only where it is needed (the synthetic world, .pcd/.ply scans), so the
network, training and evaluation run on machines without its large wheel."""

from __future__ import annotations

from types import ModuleType

from lcpr_jax.errors import MissingPackageError


def import_open3d(purpose: str) -> ModuleType:
    """The `open3d` module, or MissingPackageError naming `purpose` and the extra to install."""
    try:
        import open3d
    except ImportError as err:
        raise MissingPackageError(
            f"{purpose} needs Open3D, which cannot be imported here ({err}); install the "
            'project\'s open3d extra (pip install -e ".[open3d]") or the open3d package'
        ) from err
    return open3d
