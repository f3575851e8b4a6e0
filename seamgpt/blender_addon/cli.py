"""`seamgpt blender-addon`: write the installable zip of the Blender add-on.

    seamgpt blender-addon                                   # -> seamgpt_out/seamgpt_blender.zip
    seamgpt blender-addon -o /tmp/seamgpt_blender.zip
    # Blender 4.2+: Edit > Preferences > Add-ons > (menu) Install from Disk... > the zip

The zip holds one folder, `seamgpt_blender/` (not `seamgpt`, so it never shadows the seamgpt
package in a Python that has both), with the add-on's `__init__.py` (bl_info for legacy
installs), `bridge.py` and a `blender_manifest.toml` (Blender 4.2+ extensions).
"""

from __future__ import annotations

import zipfile
from pathlib import Path

from seamgpt.seam_extract.files import atomic_path

ADDON_DIR = Path(__file__).resolve().parent
ADDON_NAME = "seamgpt_blender"
FILES = ("__init__.py", "bridge.py")


def manifest() -> str:
    from seamgpt import __version__

    return f'''schema_version = "1.0.0"
id = "{ADDON_NAME}"
version = "{__version__}"
name = "seamgpt"
tagline = "UV seams and atlas from seamgpt: artist seams, a model checkpoint or the xatlas baseline"
maintainer = "seamgpt"
type = "add-on"
tags = ["UV"]
blender_version_min = "4.2.0"
license = ["SPDX:Apache-2.0"]

[permissions]
files = "Writes the mesh to a temporary OBJ for the seamgpt command and reads its result"
'''


def write_zip(path: str | Path) -> Path:
    """The add-on as an installable zip at `path`; returns it."""
    path = Path(path)
    if path.suffix.lower() != ".zip":
        raise ValueError(f"{path}: the add-on file must end in .zip")
    with atomic_path(path) as tmp, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        for name in FILES:
            z.write(ADDON_DIR / name, f"{ADDON_NAME}/{name}")
        z.writestr(f"{ADDON_NAME}/blender_manifest.toml", manifest())
    return path


def _run(args) -> int:
    out = write_zip(args.output)
    print(f"{out}: Blender add-on; install it in Blender with Edit > Preferences > Add-ons > Install from Disk, "
          "then set its 'seamgpt command' preference if `seamgpt` is not on Blender's PATH")
    return 0


def register(sub) -> None:
    p = sub.add_parser("blender-addon", help="write the Blender add-on's installable zip", description=__doc__.split("\n\n")[0],
                       epilog="then in Blender: select a mesh, Object > seamgpt: unwrap (artist, model or baseline seams)")
    p.add_argument("-o", "--output", default="seamgpt_out/seamgpt_blender.zip", help="the zip to write")
    p.set_defaults(func=_run)
