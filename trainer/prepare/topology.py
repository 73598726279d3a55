"""Fixed index sets on mediapipe's 478-point face mesh and its triangle list (from the tessellation
edges that the mediapipe wheel ships: 3-cliques, minus those covered by three smaller ones)."""

from __future__ import annotations

import collections
import functools

import numpy as np

N_VERTICES = 478  # 468 mesh points + 10 iris points (468..477)
N_MESH = 468

# points that move with the skull, not with the jaw, lips or eyelids: forehead, nose bridge and tip,
# eye corners, temples
RIGID_IDS = np.array([10, 151, 9, 8, 168, 6, 197, 195, 5, 4, 1, 33, 133, 362, 263, 127, 356, 21, 251, 54,
                      284, 103, 332, 67, 297, 109, 338, 162, 389, 98, 327, 71, 301, 68, 298, 104, 333],
                     np.int32)
# the inner lip ring, in order around the mouth opening
INNER_LIP_RING = np.array([78, 191, 80, 81, 82, 13, 312, 311, 310, 415, 308, 324, 318, 402, 317, 14, 87,
                           178, 88, 95], np.int32)
EYE_OUTER = (33, 263)  # subject's right / left outer eye corners (image left / right when frontal)
NOSE_BRIDGE, CHIN, FOREHEAD, SUBNASALE = 168, 152, 10, 2
# eyelids: (upper, lower, corner a, corner b) for the subject's right and left eye
EYELIDS = ((159, 145, 33, 133), (386, 374, 362, 263))
NOMINAL_EYE_DISTANCE_M = 0.09  # outer eye corner distance of an average adult


def eye_distance(points: np.ndarray) -> float:
    """Outer eye corner distance of one mesh's points [V, 2|3] (the face's scale)."""
    points = np.asarray(points, np.float64)
    return float(np.linalg.norm(points[EYE_OUTER[0]] - points[EYE_OUTER[1]]))


@functools.lru_cache(maxsize=1)
def _connections():
    from mediapipe.python.solutions import face_mesh_connections as fmc
    return fmc


@functools.lru_cache(maxsize=1)
def lip_ids() -> np.ndarray:
    """The 40 lip contour points (outer and inner), sorted, int32 [40]."""
    return np.array(sorted({i for e in _connections().FACEMESH_LIPS for i in e}), np.int32)


@functools.lru_cache(maxsize=1)
def sharp_ids() -> np.ndarray:
    """Points whose fast events must survive temporal smoothing: the 40 lip points (closures of one
    frame) and the 32 eye-contour points (blinks), sorted, int32."""
    fmc = _connections()
    eyes = {i for e in fmc.FACEMESH_LEFT_EYE | fmc.FACEMESH_RIGHT_EYE for i in e}
    return np.array(sorted(eyes | set(lip_ids().tolist())), np.int32)


@functools.lru_cache(maxsize=1)
def face_oval_ids() -> np.ndarray:
    return np.array(sorted({i for e in _connections().FACEMESH_FACE_OVAL for i in e}), np.int32)


@functools.lru_cache(maxsize=1)
def triangles_unoriented() -> np.ndarray:
    """[F, 3] int32 triangles over the 468 mesh points."""
    edges = {tuple(sorted(e)) for e in _connections().FACEMESH_TESSELATION}
    adj = collections.defaultdict(set)
    for a, b in edges:
        adj[a].add(b)
        adj[b].add(a)
    tris = set()
    for a, b in edges:
        for c in adj[a] & adj[b]:
            tris.add(tuple(sorted((a, b, c))))
    # a clique is spurious when a fourth point d splits it into three triangles that all exist
    spurious = set()
    for a, b, c in tris:
        for d in adj[a] & adj[b] & adj[c]:
            inner = [tuple(sorted(t)) for t in ((a, b, d), (b, c, d), (a, c, d))]
            if all(t in tris for t in inner):
                spurious.add((a, b, c))
    return np.array(sorted(tris - spurious), np.int32)


def oriented_triangles(neutral: np.ndarray) -> np.ndarray:
    """Triangles wound so that (v1 - v0) x (v2 - v0) points out of the face (towards -z, the camera,
    on the front), given the neutral shape [478, 3] in head coordinates."""
    tris = triangles_unoriented().copy()
    v = neutral[tris]
    n = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
    centre = neutral[:N_MESH].mean(0) + np.array([0.0, 0.0, 0.07])  # inside the head, behind the face
    outward = np.einsum("ij,ij->i", n, v.mean(1) - centre) > 0
    tris[~outward] = tris[~outward][:, [0, 2, 1]]
    return tris


def articulation_ids(neutral: np.ndarray) -> np.ndarray:
    """Vertices the articulation stream moves: the lips plus the lower face below the subnasale
    (jaw, chin, lower cheeks), int32 sorted. Iris points never belong."""
    below = np.nonzero(neutral[:N_MESH, 1] > neutral[SUBNASALE, 1])[0]
    return np.array(sorted(set(below.tolist()) | set(lip_ids().tolist())), np.int32)
