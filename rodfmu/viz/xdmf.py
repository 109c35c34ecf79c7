"""An XDMF sidecar (``run.xmf`` next to ``run.h5``) that ParaView and VisIt open directly.

The sidecar is a temporal collection of polylines (one 2-node segment per cell); every
time step points into the results file itself, so nothing recorded is copied:

- Geometry and the node attribute ``position``: ``results/centerline[k]``;
- ``curvature`` (κ1, κ2, κ3, body frame; κ3 is the twist) and ``speed`` |v|: derived from the
  recorded frames and centerline (:func:`rodfmu.viz.results.nodal_field`), stored once in
  ``xdmf/fields`` of the results file because they are not recorded by the solver;
- ``s``, the arc length of each node.

XDMF's own way to address row k of a 3-D array is a HyperSlab, which not every reader
understands; so each row is exposed as an HDF5 *virtual dataset* ``xdmf/<name>/<k>`` that maps
onto that row (no data is copied; HDF5 ≥ 1.10 resolves it for any reader) and the XML
refers to those with plain ``file.h5:/path`` references.
"""
from __future__ import annotations

import os
from pathlib import Path
from xml.sax.saxutils import escape

import h5py
import numpy as np

from ..io import atomic_h5, write_text_atomic
from .results import Results, ResultsError, curvature_vector, nodal_field

GROUP = "xdmf"


def _virtual_rows(fh: h5py.File, source: str, target: str) -> None:
    """``target/<k>`` = row k of dataset ``source`` (same file), as virtual datasets.

    h5py's low-level API: about four times faster than ``VirtualLayout`` per dataset, which
    matters for records of thousands of samples."""
    from h5py import h5d, h5p, h5s
    src = fh[source]
    row = src.shape[1:]
    src_space = h5s.create_simple(src.shape)
    row_space = h5s.create_simple(row)
    dtype = src.id.get_type()
    grp = fh.require_group(target)
    name = source.encode()
    for k in range(src.shape[0]):
        dcpl = h5p.create(h5p.DATASET_CREATE)
        src_space.select_hyperslab((k,) + (0,) * len(row), (1,) + row)
        dcpl.set_virtual(row_space, b".", name, src_space)
        h5d.create(grp.id, f"{k:06d}".encode(), dtype, row_space, dcpl=dcpl).close()


def add_views(fh: h5py.File, path) -> tuple[int, int, list[str]]:
    """Write the ``xdmf`` group into the open results file ``fh`` (named ``path``); returns
    (samples, nodes, field names)."""
    res = Results(Path(path), fh)
    res.require_shape("an XDMF file")
    n, nodes = res.shape_of("centerline")[:2]
    fields = {"curvature": curvature_vector(res), "speed": nodal_field(res, "speed")}
    if "state" in res and res.shape_of("state")[-1] == 12:
        fields["tension"] = nodal_field(res, "tension")
    s = np.arange(nodes) * res.ds
    if GROUP in fh:
        del fh[GROUP]
    g = fh.create_group(GROUP)
    g.attrs["about"] = ("views for the XDMF sidecar: virtual rows of results/*, fields "
                        "derived from the recorded shape")
    cells = np.arange(nodes - 1, dtype=np.int64)
    g.create_dataset("topology", data=np.stack([cells, cells + 1], axis=1))
    g.create_dataset("s", data=s)
    for name, data in fields.items():
        g.create_dataset(f"fields/{name}", data=data)
    _virtual_rows(fh, "results/centerline", f"{GROUP}/centerline")
    for name in fields:
        _virtual_rows(fh, f"{GROUP}/fields/{name}", f"{GROUP}/{name}")
    return n, nodes, list(fields)


def _item(h5name: str, path: str, dims, number="Float", precision=8) -> str:
    d = " ".join(str(x) for x in dims)
    return (f'<DataItem Dimensions="{d}" NumberType="{number}" Precision="{precision}" '
            f'Format="HDF">{escape(h5name)}:{path}</DataItem>')


def _attribute(name: str, kind: str, item: str) -> str:
    return (f'      <Attribute Name="{name}" AttributeType="{kind}" Center="Node">\n'
            f'        {item}\n      </Attribute>\n')


def write_xdmf(results, xmf=None, verify: bool = True) -> Path:
    """Write the sidecar of the results file ``results`` (default ``<results>.xmf`` beside it)
    and the ``xdmf`` group it points at; returns the sidecar's path. The file is checked
    first (:meth:`Results.open`, ``verify``: its checksum) and rewritten whole: a copy with
    the group rebuilt replaces it by one rename, then the sidecar is replaced the same way."""
    path = Path(results)
    with Results.open(path, verify=verify):
        pass
    with atomic_h5(path, copy_of=path) as fh:
        add_views(fh, path)
    return write_sidecar(path, xmf)


def write_sidecar(path, xmf=None) -> Path:
    """The XML sidecar of the results file ``path`` whose ``xdmf`` group is written."""
    path = Path(path)
    xmf = path.with_suffix(".xmf") if xmf is None else Path(xmf)
    with Results.open(path, verify=False) as res:
        t = res.t
        n, nodes = res.shape_of("centerline")[:2]
        fields = [k for k in ("curvature", "speed", "tension") if f"{GROUP}/{k}" in res.fh]
    try:
        rel = os.path.relpath(path.resolve(), xmf.resolve().parent)
    except ValueError:            # another drive (Windows)
        rel = str(path.resolve())
    ncell = nodes - 1
    kinds = {"curvature": ("Vector", (nodes, 3)), "speed": ("Scalar", (nodes,)),
             "tension": ("Scalar", (nodes,))}
    out = ['<?xml version="1.0" encoding="utf-8"?>\n<Xdmf Version="3.0">\n  <Domain>\n',
           '  <Grid Name="rod" GridType="Collection" CollectionType="Temporal">\n']
    topo = _item(rel, f"/{GROUP}/topology", (ncell, 2), "Int", 8)
    s_item = _item(rel, f"/{GROUP}/s", (nodes,))
    for k in range(n):
        row = f"{k:06d}"
        geo = _item(rel, f"/{GROUP}/centerline/{row}", (nodes, 3))
        out.append(f'    <Grid Name="rod_{row}" GridType="Uniform">\n'
                   f'      <Time Value="{float(t[k])!r}"/>\n'
                   f'      <Topology TopologyType="Polyline" NumberOfElements="{ncell}" '
                   f'NodesPerElement="2">\n        {topo}\n      </Topology>\n'
                   f'      <Geometry GeometryType="XYZ">\n        {geo}\n      </Geometry>\n')
        out.append(_attribute("position", "Vector", geo))
        for name in fields:
            kind, dims = kinds[name]
            out.append(_attribute(name, kind, _item(rel, f"/{GROUP}/{name}/{row}", dims)))
        out.append(_attribute("s", "Scalar", s_item))
        out.append("    </Grid>\n")
    out.append("  </Grid>\n  </Domain>\n</Xdmf>\n")
    return write_text_atomic(xmf, "".join(out))


__all__ = ["write_xdmf", "add_views", "write_sidecar", "ResultsError"]
