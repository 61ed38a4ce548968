"""Fetch, verify and unpack real nuScenes into dataset.root (or validate an existing dataroot).

Reads the ``dataset`` section (source must be nuscenes; version; optional test_version;
root) and the ``download`` section. ``v1.0-mini`` comes from ``download.mini_url``;
``v1.0-trainval`` / ``v1.0-test`` from ``download.archives`` (signed URLs or local paths).
Writes ``<root>/manifest.json`` and, last, ``<root>/<version>/.complete``.
"""

from __future__ import annotations

import logging

log = logging.getLogger(__name__)


def add_arguments(parser) -> None:
    parser.add_argument("--out", default=None,
                        help="also write the summary (root, versions, counts, archives fetched) as JSON here")


def run(args) -> int:
    from allogrid import params as params_mod
    from allogrid.data.nuscenes_dataroot import prepare
    from allogrid.writable import check_outputs

    params = params_mod.load(args.params)
    # an existing dataroot is only validated and may be read-only (prepare says so itself)
    check_outputs(files=[args.out])
    summary = prepare(params["dataset"], params["download"])
    if args.out:
        import json

        from allogrid.atomic import write_text_atomic

        write_text_atomic(args.out, json.dumps(summary, indent=2) + "\n")
    for version, counts in summary["versions"].items():
        log.info("%s/%s complete: %d scenes, %d samples, %d LIDAR_TOP files", summary["root"],
                 version, counts["scenes"], counts["samples"], counts["lidar_files"])
    return 0
