"""The process's one offscreen render context, shared by every model the depth cameras render.

``mujoco.Renderer`` makes a GL context and an ``MjrContext`` per model, and the MjrContext uploads every
mesh and texture of its model: about 0.2 s for a trial scene, whose robot alone has ~130k visual
triangles. Trial scenes differ from one another only in the pair's meshes (docs/guides/sensors.md,
"Rendering the scan"). So the process keeps one GL context and one MjrContext (:class:`OffscreenContext`), and
before a model is drawn the context is made to hold exactly that model's data:

* each mesh slot whose data (vertices, normals, texture coordinates, faces, convex hull) are not
  exactly those of the model's mesh of that index is uploaded again (``mjr_uploadMesh``,
  :func:`same_meshes`); the robot's meshes, equal in every scene, stay;
* everything else an MjrContext takes from its model (textures, the materials' textures, planes,
  height fields, skins, the visual options, the model's extent) is compared as a whole, and a
  difference, or a model with more meshes than the context has slots, rebuilds the MjrContext.

So a model is always drawn with its own data, and its images equal a fresh ``mujoco.Renderer``'s.

:class:`DepthSegmentationRenderer` renders one model's depth [m] and segmentation (object id, object
type) from ONE pass per camera: ``mujoco.Renderer`` draws depth and segmentation with the same pass
(segmentation flags), twice; here one pass is read back once, colour and depth together, and decoded
as ``mujoco.Renderer`` decodes it, bit for bit. Given the geoms that matter (``targets``), a geom whose
screen footprint cannot reach the targets' screen rectangle, or that lies wholly behind the targets,
is not drawn (:func:`hidden_geoms`): every pixel where a target could show is unchanged, the other
pixels may show what is behind a skipped geom.

One thread at a time: an OpenGL context is current in one thread.
"""

from __future__ import annotations

import atexit
import functools
import hashlib
import warnings

import mujoco
import numpy as np

_MAX_GEOM = 10_000  # mujoco.Renderer's scene size
_FONT_SCALE = mujoco.mjtFontScale.mjFONTSCALE_150  # mujoco.Renderer's
HIDE_MARGIN_PX = 2.0  # a skipped geom's screen rectangle stays this far [px] from the targets'
_DEPTH_MARGIN = 1e-4  # [m] a geom is behind the targets when its nearest corner is this much farther than their farthest


@functools.cache
def _field_names(kind: type) -> tuple[str, ...]:
    return tuple(k for k in sorted(dir(kind)) if not k.startswith("_") and not callable(getattr(kind, k, None)))


def _struct_bytes(obj: object) -> bytes:
    """Every public field of a small MuJoCo struct (``model.vis.quality`` ...) as bytes."""
    return repr([(k, np.asarray(getattr(obj, k)).tolist()) for k in _field_names(type(obj))]).encode()


@functools.cache
def _context_arrays() -> tuple[str, ...]:
    """The model arrays an MjrContext draws from besides the meshes: textures, height fields, skins and the
    materials' texture fields."""
    names = _field_names(mujoco.MjModel)
    return tuple(k for k in names if k.startswith(("tex_", "hfield_", "skin_"))) + ("mat_texid", "mat_texuniform", "mat_texrepeat")


def render_signature(model: mujoco.MjModel) -> bytes:
    """Digest of everything an MjrContext takes from ``model`` except the meshes: two models with the same
    signature need the same context but for the meshes. Conservative: all texture, height-field and skin
    arrays, the materials' texture fields, the planes, every visual option and the extent."""
    h = hashlib.sha256()
    for part in (model.vis.global_, model.vis.quality, model.vis.map, model.vis.rgba, model.vis.headlight):
        h.update(_struct_bytes(part))
    h.update(np.float64(model.stat.extent).tobytes())
    for name in _context_arrays():
        a = np.asarray(getattr(model, name))
        h.update(f"{name}{a.dtype}{a.shape}".encode())
        h.update(a.tobytes())
    planes = model.geom_type == int(mujoco.mjtGeom.mjGEOM_PLANE)
    for a in (model.geom_size[planes], model.geom_matid[planes]):
        h.update(a.tobytes())
    return h.digest()


def _graph_sizes(model: mujoco.MjModel) -> np.ndarray:
    """Length of each mesh's convex-hull graph in ``mesh_graph`` (0 without one): numvert, numface, then
    3 numvert + 6 numface ints, the hull's faces last (what ``mjr_uploadMesh`` reads)."""
    adr = model.mesh_graphadr
    has = adr >= 0
    sizes = np.zeros(model.nmesh, np.int64)
    if has.any():
        nv, nf = model.mesh_graph[adr[has]], model.mesh_graph[adr[has] + 1]
        sizes[has] = 2 + 3 * nv.astype(np.int64) + 6 * nf.astype(np.int64)
    return sizes


def same_meshes(new: mujoco.MjModel, old: mujoco.MjModel) -> np.ndarray:
    """For each mesh index both models have, whether ``mjr_uploadMesh`` would upload the same thing: the same
    vertices, normals, texture coordinates, faces (vertex, normal and texture indices) and convex hull, at the
    same places in the models' arrays. (min(nmesh),) bool."""
    n = min(new.nmesh, old.nmesh)
    same = np.ones(n, bool)
    segments = (  # (data array, first row of each mesh, rows of each mesh)
        ("mesh_vert", new.mesh_vertadr, new.mesh_vertnum, old.mesh_vertadr, old.mesh_vertnum),
        ("mesh_normal", new.mesh_normaladr, new.mesh_normalnum, old.mesh_normaladr, old.mesh_normalnum),
        ("mesh_texcoord", new.mesh_texcoordadr, new.mesh_texcoordnum, old.mesh_texcoordadr, old.mesh_texcoordnum),
        ("mesh_face", new.mesh_faceadr, new.mesh_facenum, old.mesh_faceadr, old.mesh_facenum),
        ("mesh_facenormal", new.mesh_faceadr, new.mesh_facenum, old.mesh_faceadr, old.mesh_facenum),
        ("mesh_facetexcoord", new.mesh_faceadr, new.mesh_facenum, old.mesh_faceadr, old.mesh_facenum),
        ("mesh_graph", new.mesh_graphadr, _graph_sizes(new), old.mesh_graphadr, _graph_sizes(old)),
    )
    for name, adr, num, old_adr, old_num in segments:
        adr, num = adr[:n].astype(np.int64), num[:n].astype(np.int64)
        same &= (adr == old_adr[:n]) & (num == old_num[:n])
        check = same & (num > 0)
        if not check.any():
            continue
        lo, hi = adr[check], adr[check] + num[check]
        a, b = getattr(new, name), getattr(old, name)
        end = int(hi.max())
        if end > min(len(a), len(b)):
            same[check] &= hi <= min(len(a), len(b))
            end = min(len(a), len(b))
        width = int(np.prod(a.shape[1:], dtype=np.int64))
        bad_rows = np.flatnonzero(a[:end] != b[:end]) // width  # sorted
        same[check] &= np.searchsorted(bad_rows, lo) == np.searchsorted(bad_rows, np.minimum(hi, end))
    return same


class OffscreenContext:
    """One GL context and one MjrContext for the process, made to hold the model about to be drawn.

    ``builds`` counts MjrContexts made, ``mesh_uploads`` meshes uploaded into an existing one (for tests
    and benchmarks). :meth:`close` frees both contexts; the next use makes new ones."""

    def __init__(self) -> None:
        self._gl = None
        self._mjr: mujoco.MjrContext | None = None
        self._signature: bytes | None = None
        self._capacity = 0  # mesh slots of the MjrContext
        self._held: mujoco.MjModel | None = None  # slots [0, nmesh) hold this model's meshes
        self._scene: mujoco.MjvScene | None = None
        self.builds = 0
        self.mesh_uploads = 0

    @property
    def is_open(self) -> bool:
        return self._mjr is not None

    def hold(self, model: mujoco.MjModel, signature: bytes) -> mujoco.MjrContext:
        """Make the GL context current and the MjrContext hold ``model`` (whose :func:`render_signature` is
        ``signature``); return the MjrContext."""
        if self._gl is None:
            self._gl = mujoco.GLContext(model.vis.global_.offwidth, model.vis.global_.offheight)
            # exit hooks run last-registered first: this one, registered after the GL backend's (made with the
            # first GL context), frees the contexts while the display is still open
            atexit.unregister(self.close)
            atexit.register(self.close)
        self._gl.make_current()
        if self._held is model and self._mjr is not None:
            return self._mjr
        if self._mjr is None or self._held is None or signature != self._signature or model.nmesh > self._capacity:
            self._free_mjr()
            self._mjr = mujoco.MjrContext(model, _FONT_SCALE.value)
            mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, self._mjr)
            self._mjr.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR  # as mujoco.Renderer reads depth
            self._signature, self._capacity = signature, model.nmesh
            self.builds += 1
        else:
            same = same_meshes(model, self._held)
            self._held = None  # until every slot holds this model's mesh: a fault part-way forces a rebuild
            for i in range(model.nmesh):
                if i >= len(same) or not same[i]:  # beyond the held model's meshes a slot holds an older one
                    mujoco.mjr_uploadMesh(model, self._mjr, i)
                    self.mesh_uploads += 1
        self._held = model
        return self._mjr

    def scene_for(self, model: mujoco.MjModel) -> mujoco.MjvScene:
        """An abstract scene for ``model``: one shared by every model without skins or flexes (the only
        model-dependent buffers of an mjvScene), a new one otherwise."""
        if model.nskin or model.nflex:
            return mujoco.MjvScene(model, _MAX_GEOM)
        if self._scene is None:
            self._scene = mujoco.MjvScene(model, _MAX_GEOM)
        return self._scene

    def _free_mjr(self) -> None:
        if self._mjr is not None:
            self._gl.make_current()
            self._mjr.free()
        self._mjr, self._signature, self._capacity, self._held = None, None, 0, None

    def close(self) -> None:
        """Free the MjrContext and the GL context."""
        self._free_mjr()
        self._scene = None
        if self._gl is not None:
            self._gl.free()
            self._gl = None


CONTEXT = OffscreenContext()


def release_context() -> None:
    """Free the process's offscreen context (also run at interpreter exit)."""
    CONTEXT.close()


def _window_points(points: np.ndarray, cam: mujoco.MjvGLCamera, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """GL window coordinates (u right, v up) [px] and eye depths [m] of world ``points`` (...,3), with the
    view and the frustum ``mjr_render`` sets up from ``cam`` (perspective)."""
    eye = np.asarray(cam.pos, np.float64)
    fwd = np.asarray(cam.forward, np.float64)
    fwd /= np.linalg.norm(fwd)
    right = np.cross(fwd, np.asarray(cam.up, np.float64))
    right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    rel = points - eye
    x, y, d = rel @ right, rel @ up, rel @ fwd
    near, top, bottom = cam.frustum_near, cam.frustum_top, cam.frustum_bottom
    half_w = cam.frustum_width or 0.5 * width / height * (top - bottom)
    with np.errstate(divide="ignore", invalid="ignore"):
        u = 0.5 * width * (1.0 + (near * x / d - cam.frustum_center) / half_w)
        v = 0.5 * height * (1.0 + (near * y / d - 0.5 * (top + bottom)) / (0.5 * (top - bottom)))
    return np.stack([u, v], axis=-1), d


def _box_corners(model: mujoco.MjModel, data: mujoco.MjData, geoms: np.ndarray) -> np.ndarray:
    """World corners (G,8,3) [m] of each geom's bounding box (``geom_aabb``, in the geom's frame)."""
    aabb = model.geom_aabb[geoms]
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], np.float64)
    local = aabb[:, None, :3] + signs[None] * aabb[:, None, 3:]
    R = data.geom_xmat[geoms].reshape(-1, 3, 3)
    return np.einsum("gij,gkj->gki", R, local) + data.geom_xpos[geoms][:, None, :]


def hidden_geoms(model: mujoco.MjModel, data: mujoco.MjData, scene: mujoco.MjvScene, targets: np.ndarray,
                 width: int, height: int) -> tuple[list[int], np.ndarray | None]:
    """Scene geoms that cannot change a pixel where a ``targets`` geom (model geom ids) could show.

    Returns the scene indices to skip and the targets' screen rectangle ``[u0, v0, u1, v1]`` (GL window
    coordinates [px]; ``None`` when nothing is skipped). Bounds are conservative: each geom's bounding box,
    projected with the scene camera's own view and frustum. A geom is skipped when its rectangle stays
    :data:`HIDE_MARGIN_PX` away from the targets', or when its nearest corner is farther than the targets'
    farthest (depth test: it can win no target pixel). Only model geoms with a box (no planes) are skipped,
    only for a perspective camera with every target corner in front of it."""
    cam = mujoco.mjv_averageCamera(scene.camera[0], scene.camera[1])
    if cam.orthographic:
        return [], None
    objtype = int(mujoco.mjtObj.mjOBJ_GEOM)
    index, objid = [], []
    for i, g in enumerate(scene.geoms[:scene.ngeom]):
        if g.objtype == objtype and g.segid >= 0 and g.type != int(mujoco.mjtGeom.mjGEOM_PLANE):
            index.append(i)
            objid.append(g.objid)
    if not index:
        return [], None
    objid = np.asarray(objid)
    is_target = np.isin(objid, targets)
    if not is_target.any() or is_target.all():
        return [], None
    window, depth = _window_points(_box_corners(model, data, objid), cam, width, height)
    near = cam.frustum_near
    t_window, t_depth = window[is_target].reshape(-1, 2), depth[is_target].ravel()
    if not np.all(t_depth > near):
        return [], None
    lo, hi = t_window.min(axis=0), t_window.max(axis=0)
    behind = depth.min(axis=1) > t_depth.max() + _DEPTH_MARGIN
    in_front = np.all(depth > near, axis=1)  # a box crossing the near plane has no bounded rectangle
    g_lo, g_hi = window.min(axis=1), window.max(axis=1)
    apart = np.any((g_hi < lo - HIDE_MARGIN_PX) | (g_lo > hi + HIDE_MARGIN_PX), axis=1)
    skip = ~is_target & (behind | (in_front & apart))
    return [index[k] for k in np.flatnonzero(skip)], np.concatenate([lo, hi])


def ensure_buffer(model: mujoco.MjModel, width: int, height: int) -> None:
    """Grow ``model``'s offscreen buffer to at least ``width`` x ``height`` [px] (it sizes render targets only, never
    the physics)."""
    vis = model.vis.global_
    vis.offwidth, vis.offheight = max(vis.offwidth, width), max(vis.offheight, height)


class DepthSegmentationRenderer:
    """Depth and segmentation images of one model's fixed cameras, drawn in the process's shared context.

    :meth:`render` returns what ``mujoco.Renderer`` returns in depth mode ((H,W) float32 [m]) and in
    segmentation mode ((H,W,2) int32: object id and type, -1 for background), from one pass."""

    def __init__(self, model: mujoco.MjModel, height: int, width: int, context: OffscreenContext = CONTEXT):
        if width > model.vis.global_.offwidth or height > model.vis.global_.offheight:
            raise ValueError(f"render size {width}x{height} [px] exceeds the model's offscreen buffer "
                             f"{model.vis.global_.offwidth}x{model.vis.global_.offheight} (visual/global offwidth, offheight)")
        self.model, self.height, self.width = model, height, width
        self.context = context
        self.signature = render_signature(model)
        self.scene = context.scene_for(model)
        self.option = mujoco.MjvOption()
        self.camera = mujoco.MjvCamera()
        self.camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._rect = mujoco.MjrRect(0, 0, width, height)
        self._rgb = np.empty((height, width, 3), np.uint8)
        self._depth = np.empty((height, width), np.float32)
        # mujoco.Renderer's conversion of the depth buffer to metres, in its float32/float64 steps
        extent = model.stat.extent
        znear, zfar = np.float32(model.vis.map.znear * extent), np.float32(model.vis.map.zfar * extent)
        c_coef = -(zfar + znear) / (zfar - znear)
        d_coef = -(np.float32(2) * zfar * znear) / (zfar - znear)
        self._c, self._d = np.float32(-0.5) * c_coef - np.float32(0.5), np.float32(-0.5) * d_coef
        self._zfar, self._znear = zfar, znear
        self.hidden = 0  # geoms skipped over all renders (for tests and benchmarks)
        context.hold(model, self.signature)  # a context that cannot start fails here, before any render

    def render(self, data: mujoco.MjData, camera: int, targets: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Depth (H,W) float32 [m] and segmentation (H,W,2) int32 of fixed camera ``camera`` (an id).

        ``targets`` (model geom ids): skip geoms that cannot change a pixel where these could show
        (:func:`hidden_geoms`). The images are then exact wherever a target could show."""
        model, scene = self.model, self.scene
        if not 0 <= camera < model.ncam:
            raise ValueError(f"camera id {camera} is out of range [0, {model.ncam})")
        con = self.context.hold(model, self.signature)
        self.camera.fixedcamid = camera
        mujoco.mjv_updateScene(model, data, self.option, None, self.camera, mujoco.mjtCatBit.mjCAT_ALL.value, scene)
        skipped, rect = hidden_geoms(model, data, scene, targets, self.width, self.height) if targets is not None else ([], None)
        geoms = scene.geoms
        for i in skipped:  # mjr_render's segmentation pass draws only geoms with segid >= 0
            geoms[i].segid = -1
        depth, seg, segimage = self._draw(scene, con)
        if skipped and not self._targets_inside(scene, segimage, targets, rect):
            warnings.warn("offscreen: a target's pixels left its predicted screen rectangle; rendering every geom",
                          RuntimeWarning, stacklevel=2)
            mujoco.mjv_updateScene(model, data, self.option, None, self.camera, mujoco.mjtCatBit.mjCAT_ALL.value, scene)
            depth, seg, _ = self._draw(scene, con)
        else:
            self.hidden += len(skipped)
        return depth, seg

    def _draw(self, scene: mujoco.MjvScene, con: mujoco.MjrContext) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One segmentation pass: depth [m] and (object id, type) images as ``mujoco.Renderer`` makes them
        (image rows top-down), and the segment-id image as read (GL rows bottom-up)."""
        scene.flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = True
        scene.flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = True
        mujoco.mjr_render(self._rect, scene, con)
        mujoco.mjr_readPixels(self._rgb, self._depth, self._rect, con)
        raw = self._depth.astype(np.float64)
        if scene.camera[0].orthographic:
            metric = self._zfar - raw * (self._zfar - self._znear)
        else:
            metric = self._d / (raw + self._c)
        depth = metric.astype(np.float32)[::-1]
        # each geom's colour is its segid + 1 in 24 bits, 0 the background: below 255 geoms only red is used
        if scene.ngeom < 255 and not self._rgb[:, :, 1:].any():
            segimage = self._rgb[:, :, 0]
        else:
            rgb = self._rgb.astype(np.uint32)
            segimage = rgb[:, :, 0] + rgb[:, :, 1] * (2**8) + rgb[:, :, 2] * (2**16)
        drawn = [g for g in scene.geoms[:scene.ngeom] if g.segid != -1]
        segid2output = np.full((scene.ngeom + 1, 2), -1, dtype=np.int32)
        segid2output[[g.segid + 1 for g in drawn], 0] = [g.objid for g in drawn]
        segid2output[[g.segid + 1 for g in drawn], 1] = [g.objtype for g in drawn]
        return depth, segid2output[segimage][::-1], segimage

    def _targets_inside(self, scene: mujoco.MjvScene, segimage: np.ndarray, targets: np.ndarray, rect: np.ndarray) -> bool:
        """Whether every pixel showing a target lies in its predicted rectangle (a check of the projection)."""
        is_target = np.zeros(scene.ngeom + 1, bool)
        objtype = int(mujoco.mjtObj.mjOBJ_GEOM)
        is_target[[g.segid + 1 for g in scene.geoms[:scene.ngeom]
                   if g.segid != -1 and g.objtype == objtype and g.objid in targets]] = True
        shown = is_target[segimage]
        rows, cols = np.flatnonzero(shown.any(axis=1)), np.flatnonzero(shown.any(axis=0))
        if not len(rows):
            return True
        u0, v0, u1, v1 = rect
        # a pixel is drawn when its centre (index + 0.5) is covered; half a pixel of slack for rounding
        return bool(cols[0] + 1.0 >= u0 and cols[-1] <= u1 and rows[0] + 1.0 >= v0 and rows[-1] <= v1)
