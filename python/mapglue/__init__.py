"""MapGlue: multimodal image matching and registration to georeferenced rasters.

The C++ library's bindings (Matcher, extract, evaluate, load_image, save_image, Registrar), and
register(), which registers images to a georeferenced reference as `mapglue register` does.
Batches over the machines of a cluster: mapglue.distributed.register_many.
"""
import json
import os

from ._core import *  # noqa: F401,F403  (Matcher, MatchResult, Error, extract, evaluate, ...)
from ._core import __version__, Error, Registrar, check_reference, output_dirs, write_summary


class Report:
    """One source's registration: report.json's fields as attributes (success, failure, src, ref,
    num_inliers, num_points, rms_px, rms_map, seconds, ...), and the folder it was written to."""

    def __init__(self, report, out):
        self._report = dict(report)
        self.out = os.fspath(out)

    def __getattr__(self, name):
        try:
            return self._report[name]
        except KeyError:
            raise AttributeError(name) from None

    @property
    def success(self):
        return bool(self._report.get("success", False))

    @property
    def skipped(self):
        """True when an earlier run had registered this source into `out` (nothing was redone)."""
        return bool(self._report.get("skipped", False))

    def to_dict(self):
        return dict(self._report)

    def to_json(self, indent=2):
        return json.dumps(self._report, indent=indent)

    def __repr__(self):
        state = "registered" if self.success else "failed: " + str(self._report.get("failure", ""))
        return f"<mapglue.Report {self._report.get('src', '?')} {state}>"


def register(sources, ref, out, *, outputs="auto", force=False, registrar=None, **options):
    """Registers one image (a path) or several (a list of paths) to the georeferenced raster `ref`,
    as `mapglue register SRC... --ref REF --out OUT` does: one source writes into `out`, several into
    out/<stem> each and out/summary.csv. Sources already registered there are skipped unless
    force=True. Keyword options are the CLI's (method, transform, fine, tile_size, max_tiles, cache,
    ...; see Registrar); `registrar` reuses a Registrar and its reference features across calls.
    Returns a Report for one source, a list of them for several. A source that fails is a Report
    with success False; a REF that cannot be read raises mapglue.Error. The GIL is released while
    registering."""
    one = isinstance(sources, (str, bytes, os.PathLike))
    srcs = [os.fspath(sources)] if one else [os.fspath(s) for s in sources]
    if not srcs:
        raise Error("register: no source given")
    ref = os.fspath(ref)
    check_reference(ref)
    if registrar is None:
        registrar = Registrar(**options)
    elif options:
        raise TypeError("register: pass options to the Registrar, or no registrar")
    dirs = output_dirs(os.fspath(out), srcs)
    reports = [Report(registrar.register(s, ref, d, outputs=outputs, force=force), d) for s, d in zip(srcs, dirs)]
    if not one:
        write_summary(out, [(s, d, r.to_dict()) for s, d, r in zip(srcs, dirs, reports)])
    return reports[0] if one else reports
