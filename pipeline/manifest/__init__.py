"""Manifests: walk an offline dataset layout into one Parquet table of assets, and every listed
file that was not found into a `missing` table beside it.

    seamgpt data manifest folder ../shared/meshes -o /tmp/manifest.parquet
    seamgpt data manifest objaverse ~/.objaverse/hf-objaverse-v1 -o objaverse.parquet
    seamgpt data manifest objaverse-xl ~/.objaverse -o xl.parquet        (also writes xl.missing.parquet)
    seamgpt data manifest 3d-future /data/3D-FUTURE-model -o future.parquet

One module per source layout (all offline, files already on disk, as their downloaders write
them), each a scanner `ROOT -> (candidates, missing rows)`:

- `objaverse`: Objaverse 1.0 (``~/.objaverse/hf-objaverse-v1``);
- `objaverse_xl`: the Objaverse-XL download folder (github, thingiverse, sketchfab, smithsonian);
- `three_d_future`: 3D-FUTURE-model;
- `folder`: every mesh file under a folder (the shared meshes, the demo assets).

Around them: `schema` (the manifest and missing tables' columns, `Candidate`, the missing
causes), `files` (hashing, confinement to ROOT, companion files), `table` (candidates -> the
manifest table: hashed, duplicates collapsed), `parquet` (reading and writing both tables,
within a read budget) and `sources` (the dispatch by kind, and a build spec's sources ->
OUT/manifest.parquet).

Files are confined to their ROOT: a symlink whose target leaves it is a ``missing`` row
(``outside_root``), except inside a Hugging Face cache, whose snapshot files are symlinks into
the cache's ``blobs/``: those are followed while they stay inside the cache folder
(``.../datasets--allenai--objaverse/``).

``asset_id`` is the sha256 of the main file; rows with the same asset_id collapse into the
first (sources in the order given, then path), the others are listed in ``duplicates``; their
licenses are kept in ``licenses`` and they fill the typed metadata the first lacks (an XL
Sketchfab copy takes the 1.0 metadata of the same object).

Every listed file ends in exactly one place: a manifest row (or a duplicate of one) or a
missing row (``dataset, origin, file_identifier, cause, detail``), cause one of
``schema.MISSING_CAUSES``: listed = found + missing.
"""
