"""MATLAB ``.mat`` recordings: v5 (and v4/v6/v7) through ``scipy.io.loadmat``, v7.3 (HDF5) through h5py, read into
the same structs, struct arrays and cell arrays (:func:`_load_h5`).

A channel's ``variable`` names a variable (a vector), ``name[k]`` the k-th column (0-based) of a
matrix with one row per sample (a row per channel is taken too when the matrix is wider than tall),
or ``struct.field`` a field of a struct (Simulink's "structure with time": ``logsout.signals``), ``array[k].field``
a field of the k-th element (0-based) of a struct array. A struct is a 1 × 1 struct array, as in MATLAB (``loadmat``
squeezes a 1 × 1 struct array to a struct, so the two cannot be told apart): ``s[0].field`` is ``s.field``; an n-D
struct array is indexed once per dimension (a 2 × 3 one: ``grid[i][j].field``, MATLAB's ``grid(i+1, j+1).field``;
``grid[i]`` is its row i, a struct array of 3). A cell
array is read cell by cell (``c[k]``, MATLAB's ``c{k+1}``; a struct cell's ``c[k].field``; a 2-D one's ``c[i][j]``,
MATLAB's ``c{i+1, j+1}``), and named a cell array, not a struct array (the file is read with
``struct_as_record=True``, where the two differ, and simplified as ``simplify_cells=True`` would); a cell array of
numbers only (``num2cell``'s) is read as the matrix it holds. Indices are 0-based, in square brackets: a spec in MATLAB's spelling
(``signals(1).values``, ``c{1}``) is refused with its translation (``signals[0].values``). A MATLAB object (a function handle,
an MCOS object such as the Simulink.SimulationOutput of ``save('run.mat', 'out')``, a Dataset, a timeseries: scipy's
``MatlabFunction`` and ``MatlabOpaque``) cannot be read outside MATLAB and is named by its class, not taken for a struct.
"""

from __future__ import annotations

import re
import struct
from pathlib import Path

import numpy as np

from flexid.errors import DataError
from flexid.ingest import RawRecording, field_path


def _parts(path: Path, spec: str) -> list:
    """``spec`` as a :func:`~flexid.ingest.field_path` whose first part is a variable name."""
    try:
        out = field_path(spec)
    except ValueError:
        out = []
    if not out or not isinstance(out[0], str):
        raise DataError(f"{path}: variable {spec!r} is not a name, name[k] or struct.field{_matlab_index(spec)}")
    return out


def _matlab_index(spec: str) -> str:
    """For a spec with MATLAB's indices (``signals(1)``, ``c{2}``, ``grid(2, 3)``): flexid's spelling of it."""
    def ours(m: re.Match) -> str:
        return "".join(f"[{int(k) - 1}]" for k in m.group(1).split(","))

    said = re.sub(r"[({]\s*([1-9]\d*(?:\s*,\s*[1-9]\d*)*)\s*[)}]", ours, spec)
    try:
        ok = said != spec and isinstance(field_path(said)[0], str)
    except (ValueError, IndexError):
        ok = False
    return f"; flexid's indices are 0-based, in square brackets: {said} (MATLAB's {spec})" if ok else ""


def _tail(parts: list) -> str:
    """``parts`` written as they follow a name: ``.tip``, ``[1]``, a key that is not a name as ``["tip pos"]``."""
    def one(q) -> str:
        if not isinstance(q, str):
            return f"[{q}]"
        return f".{q}" if q.isidentifier() else f'["{q}"]' if '"' not in q else f"['{q}']"
    return "".join(one(q) for q in parts)


def _spell(parts: list) -> str:
    """``parts`` (the first a name) written as a variable spec: ``run[1].tip``."""
    return _tail(parts)[1:]


#: a variable of the file that no channel names: listed in messages ("there is: ..."), not read
NOT_READ = "<not read: no channel names this variable>"


def _load(path: Path, names: set[str] | None = None) -> tuple[dict, str]:
    """The file's variables (:func:`_simplify`'s), and its version: ``"v5"`` or ``"v7.3"``.

    ``names``: the variables to read (None: every one); the others are :data:`NOT_READ`. A Simulink log holds many
    signals: reading 2 of 20 compressed variables of 10⁶ samples took 0.075 s instead of 0.72 s.
    """
    import scipy.io

    try:
        data = scipy.io.loadmat(path, squeeze_me=True, struct_as_record=True,
                                variable_names=None if names is None else sorted(names))
        if names is not None:  # the file's other variables by name, in its order (whosmat reads their headers only)
            data = {k: v for k, v in data.items() if k.startswith("__")} | {
                n: data.get(n, NOT_READ) for n, *_ in scipy.io.whosmat(path)}
        return {k: _simplify(v) for k, v in data.items()}, "v5"
    except NotImplementedError:  # v7.3: an HDF5 file with MATLAB's 512-byte header
        return _load_h5(path, names), "v7.3"
    except (scipy.io.matlab.MatReadError, ValueError, TypeError, OSError, IndexError, KeyError, struct.error) as exc:
        # scipy's own error, and what garbage makes its parser raise (random bytes: IndexError)
        if _is_hdf5(path):  # HDF5 without MATLAB's header (h5py, other tools)
            return _load_h5(path, names), "v7.3"
        raise DataError(f"{path}: not a readable MATLAB .mat file ({type(exc).__name__}: {exc})") from None


class _Structs(list):
    """A struct array's elements (dicts), as ``loadmat(simplify_cells=True)`` makes a 1-D one: a list; an n-D one's
    are its rows (each a struct array of ``shape[1:]``), so ``grid[i][j]`` is MATLAB's ``grid(i+1, j+1)``."""

    def __init__(self, items, shape: tuple):
        super().__init__(items)
        self.shape = shape


class _Cells(list):
    """The cells of a cell array whose first cell is a struct (``simplify_cells`` makes it a list too, so a cell
    array of structs of the same fields could not be told from a struct array), or of a row of a 2-D cell array."""


def _is_object(x) -> bool:
    """A MATLAB object scipy cannot read: a function handle (``MatlabFunction``) or an MCOS object
    (``MatlabOpaque``: Simulink.SimulationOutput, a Dataset, a timeseries), both structured arrays, not structs."""
    from scipy.io.matlab import MatlabFunction, MatlabOpaque

    return isinstance(x, (MatlabFunction, MatlabOpaque, _Object))


def _is_sparse(x) -> bool:
    """MATLAB's sparse matrix, as loadmat gives one (and :func:`_load_h5` a v7.3 one): a scipy.sparse matrix."""
    import scipy.sparse

    return scipy.sparse.issparse(x)


def _is_struct(x) -> bool:
    return isinstance(x, (np.ndarray, np.void)) and x.dtype.names is not None and not _is_object(x)


def _simplify(x):
    """``loadmat(simplify_cells=True)``'s nested dicts and lists, from a ``struct_as_record=True`` load (the same
    arrays: only structs are read differently), with struct arrays and cell arrays told apart.

    A struct → a dict (one with no fields: ``{}``), a struct array → :class:`_Structs` (``simplify_cells`` left an n-D one an object array of
    ``mat_struct``), a cell array whose first cell is a struct →
    :class:`_Cells` of its simplified cells, another cell array an object array of its simplified cells; anything
    else as loaded.
    """
    if x is None:  # a struct with no fields (struct_as_record=True loads one as None; simplify_cells as {})
        return {}
    if _is_struct(x) and x.ndim == 0:
        rec = x[()] if isinstance(x, np.ndarray) else x
        return {n: _simplify(rec[n]) for n in x.dtype.names}
    if _is_struct(x):
        return _Structs((_simplify(e) for e in x), x.shape)
    if isinstance(x, np.ndarray) and x.dtype == object and x.ndim and x.size and _is_struct(x[0]) and x[0].ndim == 0:
        return _Cells(_simplify(e) for e in x)
    if isinstance(x, np.ndarray) and x.dtype == object:  # another cell array: its cells simplified, in place of
        out = np.empty(x.shape, dtype=object)            # simplify_cells's (which left a struct cell a mat_struct)
        for k, e in enumerate(x.flat):
            out.flat[k] = _simplify(e)
        return out
    return x


def _is_cells(node) -> bool:
    """A cell array read cell by cell: one whose first cell is a struct, or any other but one of numbers only
    (``num2cell``'s, read as the matrix it holds)."""
    if isinstance(node, _Cells):
        return True
    return isinstance(node, np.ndarray) and node.dtype == object and (not node.size or not all(
        isinstance(e, (int, float, np.number, np.bool_)) for e in node.flat))  # {}: an empty cell array


def _shape(node) -> tuple:
    return getattr(node, "shape", None) or (len(node),)  # _Cells: 1-D


def _fields(node: dict) -> list:
    """A struct's field names (a file's variables, without loadmat's ``__header__`` and the like)."""
    return [k for k in node if not k.startswith("__")]


class _Object:
    """A v7.3 file's MATLAB object (an MCOS object such as Simulink's ``out``: a dataset MATLAB marks
    ``MATLAB_object_decode``, holding no samples), named by its class as the v5 path names scipy's."""

    def __init__(self, cls: str):
        self.cls = cls


def _is_hdf5(path: Path) -> bool:
    try:
        import h5py
    except ImportError:
        return False
    return bool(h5py.is_hdf5(path))


def _attr(item, name: str) -> str:
    value = item.attrs.get(name, b"")
    return value.decode("utf-8", "replace") if isinstance(value, bytes) else str(value)


def _load_h5(path: Path, names: set[str] | None = None) -> dict:
    """A v7.3 file's variables (those of ``names``, or all; the others :data:`NOT_READ`) as :func:`_load` reads a v5
    file's (:func:`_simplify` of what ``loadmat`` gives).

    MATLAB's layout: a struct is a group of its fields; a struct array a group whose fields are datasets of HDF5
    references (one per element, into ``#refs#``), a cell array a dataset of references (``MATLAB_class`` cell);
    arrays are stored transposed (MATLAB is column-major), a complex one as a compound of ``real`` and ``imag``,
    ``char`` as UTF-16 code units, an empty array as its dimensions (``MATLAB_empty``), a sparse one as a group.
    """
    try:
        import h5py
    except ImportError:
        raise DataError(f"{path}: a MATLAB v7.3 (HDF5) file needs h5py (pip install h5py), or save it with "
                        f"save(..., '-v7')") from None
    try:
        f = h5py.File(path, "r")
    except OSError as exc:  # a header that says v7.3 on a file that is not HDF5
        raise DataError(f"{path}: not a readable MATLAB .mat file (v7.3 is HDF5: {exc})") from None
    with f:
        try:
            return {k: _simplify(_h5_value(item)) if names is None or k in names else NOT_READ
                    for k, item in f.items() if not k.startswith("#")}
        except (KeyError, ValueError, IndexError, TypeError, OSError) as exc:  # a dangling reference, ragged fields
            raise DataError(f"{path}: not a readable MATLAB v7.3 file ({type(exc).__name__}: {exc})") from None
        except RecursionError:  # a reference to a cell or struct that holds it (MATLAB writes none; a tool may)
            raise DataError(f"{path}: not a readable MATLAB v7.3 file (its references nest without end: a cell "
                            f"or struct holds itself)") from None


def _h5_value(item):
    """A v7.3 group or dataset as ``loadmat(squeeze_me=True, struct_as_record=True)`` gives it."""
    import h5py

    cls = _attr(item, "MATLAB_class")
    return _h5_group(item, cls) if isinstance(item, h5py.Group) else _h5_dataset(item, cls)


def _h5_refs(item) -> bool:
    """Whether ``item`` is a dataset of HDF5 references (a cell array's cells, a struct array's field)."""
    import h5py

    return isinstance(item, h5py.Dataset) and h5py.check_dtype(ref=item.dtype) is not None


def _h5_listed(item) -> list[str]:
    """The field names a struct's ``MATLAB_fields`` lists, in MATLAB's order."""
    return [b"".join(np.ravel(f)).decode("utf-8", "replace") for f in item.attrs.get("MATLAB_fields", [])]


def _h5_group(group, cls: str):
    """A sparse matrix, a function handle or an MCOS enumeration (groups, not structs), a struct array or a struct."""
    if "MATLAB_sparse" in group.attrs:
        return _h5_sparse(group, cls)
    if cls == "function_handle" or group.attrs.get("MATLAB_object_decode") == 3:
        return _Object(cls or "unknown")
    names, order = [k for k in group if not k.startswith("#")], _h5_listed(group)
    names = [k for k in order if k in group] + [k for k in names if k not in order]  # MATLAB's order, not HDF5's
    if any(_h5_refs(group[k]) and _attr(group[k], "MATLAB_class") != "cell" for k in names):
        return _h5_struct_array(group, names)
    out = np.empty((), dtype=[(k, object) for k in names])
    for k in names:
        out[k][()] = _h5_value(group[k])
    return out


def _h5_struct_array(group, names: list[str]) -> np.ndarray:
    """A struct array: each field a dataset of references, one per element, all of MATLAB's shape (squeezed)."""
    picked = {k: np.squeeze(np.asarray(group[k]).T) for k in names}
    shape = next(iter(picked.values())).shape
    if any(a.shape != shape or not _h5_refs(group[k]) for k, a in picked.items()):  # a file not MATLAB's
        raise ValueError(f"the fields of struct array {group.name} are not references of one shape ("
                         + ", ".join(f"{k}: {' × '.join(map(str, a.shape)) or 1}"
                                     f"{'' if _h5_refs(group[k]) else ' numbers'}" for k, a in picked.items()) + ")")
    out = np.empty(shape, dtype=[(k, object) for k in names])
    for k, where in picked.items():
        out[k] = _h5_followed(group.file, where)
    return out


def _h5_followed(file, where: np.ndarray) -> np.ndarray:
    """What the references ``where`` point to in ``file``, each read, in an object array of their shape."""
    out = np.empty(where.shape, dtype=object)
    for ix in np.ndindex(where.shape):
        out[ix] = _h5_value(file[where[ix]])
    return out


def _h5_sparse(group, cls: str):
    """MATLAB's sparse matrix (a group of its nonzeros ``data``, their rows ``ir`` and each column's first ``jc``;
    no ``data`` when all are zero; ``MATLAB_sparse`` its number of rows) as loadmat gives one: a csc_matrix."""
    import scipy.sparse

    jc = np.ravel(group["jc"]).astype(np.int64)
    data = np.ravel(group["data"]) if "data" in group else np.zeros(0)
    if data.dtype.names == ("real", "imag"):
        data = data["real"] + 1j * data["imag"]
    ir = np.ravel(group["ir"]).astype(np.int64) if "ir" in group else np.zeros(0, dtype=np.int64)
    return scipy.sparse.csc_matrix((data.astype(bool) if cls == "logical" else data, ir, jc),
                                   shape=(int(group.attrs["MATLAB_sparse"]), jc.size - 1))


def _h5_dataset(item, cls: str):
    """An empty array, an MCOS object, a cell array, text or numbers (squeezed as loadmat squeezes them)."""
    if item.attrs.get("MATLAB_empty"):  # the dataset holds the dimensions, not data
        if cls == "struct":  # an empty struct array (struct('tip', {})): one, as loadmat gives it, not samples
            return np.empty(0, dtype=[(k, object) for k in _h5_listed(item)])
        return np.empty(0, dtype=object if cls == "cell" else np.float64)
    if "MATLAB_object_decode" in item.attrs:
        return _Object(cls or "unknown")
    if _h5_refs(item):  # a cell array (a struct array's fields are read with their group)
        cells = _h5_followed(item.file, np.squeeze(np.asarray(item).T))
        return cells[()] if not cells.ndim else cells  # a 1 × 1 cell array is its cell, as loadmat squeezes one
    a = np.asarray(item).T
    if a.dtype.names == ("real", "imag"):  # a complex array, as MATLAB stores one
        a = a["real"] + 1j * a["imag"]
    if cls == "char" and a.ndim == 2 and a.shape[0] > 1:  # a char matrix: its rows' text, as loadmat gives it
        return np.array(["".join(map(chr, row)) for row in a])
    if cls == "char":
        return "".join(map(chr, a.ravel(order="F")))
    a = np.squeeze(a)  # as loadmat squeezes: Simulink's 2 × 1 × n values of a [2 1] signal are 2 × n, v[1] a row
    return a[()] if not a.ndim else a  # a 1 × 1 array a scalar


def _kind(node) -> str:
    """What a struct array or a cell array is, for a message: "a struct array of 2 elements", "a 2 × 3 struct array"."""
    if _is_cells(node):
        shape = _shape(node)
        if not len(node):
            return "an empty cell array"
        return f"a {' × '.join(map(str, shape))} cell array" if len(shape) > 1 else f"a cell array of {len(node)} cells"
    if not len(node):
        return f"an empty struct array ({' × '.join(map(str, node.shape)) if len(node.shape) > 1 else 0} elements)"
    if len(node.shape) > 1:
        return f"a {' × '.join(map(str, node.shape))} struct array"
    return f"a struct array of {len(node)} elements"


def _name_one(node, base: str, field: str) -> str:
    """How to name one element (``field``: what follows it, ``.tip``) of the struct or cell array ``base``."""
    if not len(node):
        return "it holds no samples"
    shape, cells = _shape(node), _is_cells(node)
    if len(shape) > 1:
        ix = "ijklmn"[:len(shape)]
        paren = "{}" if cells else "()"
        return (f"{'name a cell' if cells else 'name one element'}: {base}{''.join(f'[{c}]' for c in ix)}"
                f"{'' if cells else field} ({', '.join(f'{c} from 0 to {n - 1}' for c, n in zip(ix, shape))}: "
                f"MATLAB's {base}{paren[0]}{', '.join(f'{c}+1' for c in ix)}{paren[1]})")
    if cells:  # MATLAB's spelling of a cell of a variable (a row of a 2-D cell array has none as short)
        matlab = f": MATLAB's {base}{{k+1}}" if "[" not in base else ""
        return f"name a cell: {base}[k] (k from 0{matlab})" + (
            f", a field of a struct cell: {base}[k]{field}" if field != ".field" else "")
    return f"name one: {base}[k]{field} (k from 0)"


def _class_of(node) -> str:
    """A MATLAB object's class: a function handle's, the name scipy keeps in an MCOS object's ``s2``, or a v7.3 one's."""
    if isinstance(node, _Object):
        return node.cls
    if node.dtype.names and "function_handle" in node.dtype.names:
        return "function_handle"
    try:
        name = np.asarray(node).ravel()[0]["s2"]
        return name.decode() if isinstance(name, bytes) else str(name)
    except (IndexError, KeyError, ValueError, UnicodeDecodeError):
        return "unknown"


def _object_error(path: Path, spec: str, base: str, node) -> DataError:
    """``base`` (what ``spec`` starts with) is a MATLAB object: what it is, and how to save its signals instead."""
    cls = _class_of(node)
    say = f"{path}: variable {spec!r}: {base!r} is a MATLAB object of class {cls}, which cannot be read outside MATLAB"
    if cls == "function_handle":
        return DataError(f"{say} (a function handle holds no samples)")
    data = {"timeseries": f"{base}.Data", "Simulink.SimulationData.Dataset": f"{base}{{1}}.Values.Data",
            "Simulink.SimulationOutput": f"{base}.logsout{{1}}.Values.Data"}.get(cls, "out.logsout{1}.Values.Data")
    return DataError(f"{say}; save its signals as arrays, e.g. in MATLAB: tip = {data}; t = "
                     f"{data[:-4]}Time; save('run.mat', 'tip', 't', '-v7') (then variable: tip, time: t)")


def _then(node) -> str:
    """What joins :func:`_kind` to :func:`_name_one`: "; " to how to name one, ": " to an empty array's none."""
    return "; " if len(node) else ": "


def _field(path: Path, node, parts: list, i: int, shown: str):
    """``node``'s field ``parts[i]``."""
    p, base = parts[i], _spell(parts[:i])
    if (isinstance(node, list) or _is_cells(node)) and i:  # a struct or cell array
        what = _kind(node) + (", not a struct array" if _is_cells(node) else "")
        raise DataError(f"{path}: {shown!r}: {base!r} is {what}{_then(node)}{_name_one(node, base, _tail([p]))}")
    if isinstance(node, dict) and i and not _fields(node):
        raise DataError(f"{path}: no variable {shown!r} ({base!r} is a struct with no fields)")
    if not isinstance(node, dict) or p not in node:
        have = ", ".join(_fields(node)) if isinstance(node, dict) else "none (not a struct)"
        raise DataError(f"{path}: no variable {shown!r} (there is: {have})")
    return node[p]


def _element(path: Path, node: list, p: int, shown: str):
    """Element (or cell) ``p`` of a struct (or cell) array (of an n-D one: row ``p``)."""
    if p >= len(node):
        array = "the cell array" if _is_cells(node) else "the struct array"
        if len(_shape(node)) > 1:
            raise DataError(f"{path}: {shown!r}: row {p} does not exist ({array} is "
                            f"{' × '.join(map(str, _shape(node)))})")
        what = "cell" if _is_cells(node) else "element"
        has = f"has {len(node)}" if len(node) else "is empty"
        raise DataError(f"{path}: {shown!r}: {what} {p} does not exist ({array} {has})")
    row = node[p]
    if _is_cells(node) and len(_shape(node)) == 2:
        return _Cells(row)  # a row of a 2-D cell array is cells, also one of numbers only ({1, 2; u, y}: c[0])
    return row


def _column(path: Path, node, parts: list, i: int, shown: str):
    """Column (or row, of a matrix wider than tall) ``parts[i]`` of a matrix; element 0 of a struct is the struct."""
    p = parts[i]
    if isinstance(node, dict):  # a struct is a 1 × 1 struct array (MATLAB's s(1) is s; loadmat squeezes it)
        if p == 0:
            return node
        base = _spell(parts[:i])
        raise DataError(f"{path}: {shown!r}: a struct, not a matrix (its fields: "
                        f"{', '.join(_fields(node))}); name a field: {base}.field "
                        f"(a struct is a 1 × 1 struct array: {base}[0] is the struct itself, MATLAB's {base}(1))")
    a = node if _is_sparse(node) else np.atleast_2d(np.asarray(node))
    if p and a.ndim == 2 and min(a.shape) == 1 and max(a.shape) > 1:  # a vector (loaded squeezed: 1 × n here)
        base = _spell(parts[:i])
        raise DataError(f"{path}: {shown!r}: {base!r} is a vector of {max(a.shape)} samples, not a matrix; name it "
                        f"without an index: {base}")
    wide = a.shape[0] < a.shape[1]  # wider than tall: a row per channel
    if p >= min(a.shape):
        how = (f"{a.shape[0]} × {a.shape[1]}, wider than tall: taken as {a.shape[0]} channel rows of "
               f"{a.shape[1]} samples" if wide else f"{a.shape[0]} × {a.shape[1]}: {a.shape[1]} columns")
        raise DataError(f"{path}: {shown!r}: {'row' if wide else 'column'} {p} does not exist (the matrix is "
                        f"{how})")
    a = a.T if wide else a
    return a[:, [p]].toarray().ravel() if _is_sparse(a) else a[:, p]  # a sparse one's column alone made dense


def _pick(path: Path, data: dict, spec: str) -> np.ndarray:
    node = data
    parts = _parts(path, spec)
    for i, p in enumerate(parts):
        if i and _is_object(node):
            raise _object_error(path, spec, _spell(parts[:i]), node)
        shown = spec if i == len(parts) - 1 else _spell(parts[:i + 1])
        if isinstance(p, str):
            node = _field(path, node, parts, i, shown)
        elif isinstance(node, list) or _is_cells(node):  # an element of a struct array, a cell of a cell array
            node = _element(path, node, p, shown)
        else:
            node = _column(path, node, parts, i, shown)
    if _is_object(node):
        raise _object_error(path, spec, _spell(parts), node)
    return _vector(path, node, spec)


def _vector(path: Path, node, spec: str) -> np.ndarray:
    """The picked ``node`` as a channel's vector."""
    if isinstance(node, dict):  # a struct or a struct array where a channel's vector was wanted
        if not _fields(node):
            raise DataError(f"{path}: variable {spec!r} is a struct with no fields")
        raise DataError(f"{path}: variable {spec!r} is a struct (its fields: "
                        f"{', '.join(_fields(node))}); name a field: {spec}.field")
    if isinstance(node, list) or _is_cells(node):
        raise DataError(f"{path}: variable {spec!r} is {_kind(node)}{_then(node)}{_name_one(node, spec, '.field')}")
    if isinstance(node, str) or isinstance(node, np.ndarray) and node.dtype.kind == "U":  # numpy's cast reads digits
        raise DataError(f"{path}: variable {spec!r} is text (a MATLAB char array), not numbers")  # ['1'; '2']: 1, 2
    if np.iscomplexobj(node):  # numpy's cast would drop the imaginary part (with a ComplexWarning on stderr)
        raise DataError(f"{path}: variable {spec!r} is complex; a channel is real: save real({spec}) or abs({spec}) "
                        f"as a variable of its own")
    if _is_sparse(node) and min(node.shape) == 1:  # MATLAB's sparse vector, made dense (not a matrix: it may be huge)
        node = node.toarray()
    elif _is_sparse(node):
        raise DataError(f"{path}: variable {spec!r} is a {node.shape[0]} × {node.shape[1]} sparse matrix; a channel "
                        f"needs a vector (pick a column with {spec}[k])")
    try:
        a = np.asarray(node, dtype=np.float64)
    except (TypeError, ValueError):
        raise DataError(f"{path}: variable {spec!r} is not numeric ({type(node).__name__})") from None
    if a.ndim != 1:
        a = np.squeeze(a)
    if a.ndim != 1:
        raise DataError(f"{path}: variable {spec!r} has shape {np.shape(node)}; a channel needs a vector "
                        f"(pick a column with {spec}[k])")
    return a


def read_mat(path: Path, rec) -> RawRecording:
    specs = [ch.variable for ch in rec.channels.values()] + ([str(rec.time)] if rec.time is not None else [])
    data, version = _load(path, {_parts(path, spec)[0] for spec in specs})  # only the variables named
    channels = {name: _pick(path, data, ch.variable) for name, ch in rec.channels.items()}
    time = _pick(path, data, str(rec.time)) * rec.time_scale if rec.time is not None else None
    sizes = {n: a.size for n, a in channels.items()} | ({"t": time.size} if time is not None else {})
    if len(set(sizes.values())) > 1:
        raise DataError(f"{path}: the variables differ in length: " + ", ".join(f"{n} {s}" for n, s in sizes.items()))
    variables = {n: rec.channels[n].variable for n in channels} | ({"t": str(rec.time)} if time is not None else {})
    return RawRecording(path, channels, time=time, time_source=f"variable {rec.time!r}" if time is not None else "sample_time",
                        where=lambda name, k: f"variable {variables[name]!r}, element {k}",
                        info={"format": "mat", "version": version})

