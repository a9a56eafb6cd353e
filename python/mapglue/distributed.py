"""Registering an archive over the workers of a dask.distributed cluster.

    from mapglue.distributed import register_many
    summary = register_many(paths, "mosaic.tif", "out/")            # a LocalCluster of this machine
    summary = register_many(paths, "mosaic.tif", "out/", client=Client("tcp://scheduler:8786"))

One task per source. Each worker process builds the Registrar once (the model loaded once) and
keeps it, with the reference's features per window, for every task it runs with the same options.
The sources, REF, the model and the output folder must be at the same paths on every worker: a
shared file system. A worker that cannot read them reports that source as failed, saying so.
"""
import json
import os
import socket

import mapglue

_REGISTRARS = {}


def _registrar(options):
    key = json.dumps(options, sort_keys=True, default=str)
    if key not in _REGISTRARS:
        _REGISTRARS[key] = mapglue.Registrar(**options)
    return _REGISTRARS[key]


def _failure(src, ref, reason):
    return {"src": src, "ref": ref, "success": False, "failure": reason}


def _register_task(src, ref, folder, outputs, force, options):
    """Runs on a worker: one source, its report as a dict (a failure is a report, never an exception)."""
    host = socket.gethostname()
    for what, path in (("REF", ref), ("the model", options.get("model")), ("the source", src)):
        if path is not None and not os.access(path, os.R_OK):
            return _failure(src, ref, f"worker {host} cannot read {what} {path}: every worker needs it at the "
                                      "same path (a shared file system)")
    opts = dict(options)
    if "threads" not in opts:
        try:
            from distributed import get_worker
            opts["threads"] = max(1, int(get_worker().nthreads))
        except (ImportError, ValueError):
            pass
    try:
        return _registrar(opts).register(src, ref, folder, outputs=outputs, force=force)
    except mapglue.Error as e:
        return _failure(src, ref, str(e))


def register_many(sources, ref, out_dir, client=None, *, outputs="auto", force=False, progress=True, retries=1,
                  **options):
    """Registers every source to `ref` as `mapglue register SRC... --ref REF --out OUT_DIR` does, one
    dask.distributed task per source, and writes OUT_DIR/summary.csv, the CLI's. `client`: a
    distributed.Client; None starts a LocalCluster of this machine (a worker process per core, one
    thread each) for the call. Sources registered before into OUT_DIR are skipped unless force=True.
    A source that fails, a worker lost for good included, is a row with its reason. Keyword options
    are the Registrar's. Returns the summary: a pandas DataFrame when pandas is installed, else a
    list of dicts (the summary's columns, and `report`, each source's report)."""
    import distributed

    srcs = [os.path.abspath(os.fspath(s)) for s in sources]
    ref = os.path.abspath(os.fspath(ref))
    out_dir = os.path.abspath(os.fspath(out_dir))
    if options.get("model") is not None:
        options["model"] = os.path.abspath(os.fspath(options["model"]))
    if options.get("cache") is not None:
        options["cache"] = os.path.abspath(os.fspath(options["cache"]))
    mapglue.check_reference(ref)  # here first: a bad REF is one clear error, not a row per source
    os.makedirs(out_dir, exist_ok=True)
    folders = mapglue.output_dirs(out_dir, srcs)
    own = client is None
    cluster = None
    if own:
        cluster = distributed.LocalCluster(n_workers=os.cpu_count() or 1, threads_per_worker=1, processes=True,
                                           dashboard_address=None)
        client = distributed.Client(cluster)
    try:
        futures = [client.submit(_register_task, s, ref, d, outputs, force, options, pure=False, retries=retries,
                                 key=f"mapglue-register-{i}-{os.path.basename(s)}")
                   for i, (s, d) in enumerate(zip(srcs, folders))]
        if progress:
            distributed.progress(futures)
        reports = []
        for s, f in zip(srcs, futures):
            try:
                reports.append(f.result())
            except Exception as e:  # a task lost with its workers, or cancelled: this source's row
                reports.append(_failure(s, ref, f"{type(e).__name__}: {e}"))
    finally:
        if own:
            client.close()
            cluster.close()
    mapglue.write_summary(out_dir, [(s, d, r) for s, d, r in zip(srcs, folders, reports)])
    rows = []
    for s, d, r in zip(srcs, folders, reports):
        rows.append({"src": s, "out": d, "success": bool(r.get("success", False)),
                     "inliers": r.get("num_inliers", 0), "rms_px": r.get("rms_px", 0.0), "rms_map": r.get("rms_map"),
                     "seconds": (r.get("seconds") or {}).get("total", 0.0), "reason": r.get("failure", ""),
                     "skipped": bool(r.get("skipped", False)), "report": r})
    try:
        import pandas
    except ImportError:
        return rows
    return pandas.DataFrame(rows)
