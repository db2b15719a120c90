// The wgpu renderer's two passes (see renderer_wgpu.rs for the design):
//
// 1. `raster_vs` / `raster_fs`: rasterise the scene through a wide *pinhole* view of the camera into an
//    R32Uint visibility buffer (face index + 1, 0 = nothing) with a reversed-z Depth32Float buffer.
// 2. `resolve`: for each exact lens ray, look up the faces around the ray's pinhole position and intersect the
//    ray with each of them analytically: metric range along the ray, face normal and face index.
// 3. `sun_raster_vs` (with `raster_fs`) and `resolve_shadow`: the same for the sun's shadow rays, through an
//    orthographic view along the sun (every shadow ray projects to one point of it).

// One camera view. Vectors are vec4 so the layout is the same in WGSL and in the host's plain struct.
struct View {
    // Columns of the rotation of base_from_cam (camera-frame directions to base).
    rot0: vec4<f32>,
    rot1: vec4<f32>,
    rot2: vec4<f32>,
    // The camera's focal point in base, metres.
    origin: vec4<f32>,
    // Pinhole of the raster: fx, fy, cx, cy in texels (texel (i, j)'s centre is u = i, v = j).
    pinhole: vec4<f32>,
    // Raster width and height (texels), near plane (m), longest hit distance (m).
    raster: vec4<f32>,
    // Number of rays, threads per dispatch row, search radius (texels), unused.
    counts: vec4<u32>,
};

@group(0) @binding(0) var<uniform> view: View;

struct VertexOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) @interpolate(flat) face: u32,
};

@vertex
fn raster_vs(@location(0) position: vec3<f32>, @location(1) face: u32) -> VertexOut {
    // Camera-frame position relative to the focal point (subtracting first keeps f32 precise).
    let d = position - view.origin.xyz;
    let p = vec3<f32>(dot(view.rot0.xyz, d), dot(view.rot1.xyz, d), dot(view.rot2.xyz, d));
    // (u + 0.5)·z and (v + 0.5)·z: the pinhole pixel in texel-edge coordinates, times w = z.
    let u = view.pinhole.x * p.x + (view.pinhole.z + 0.5) * p.z;
    let v = view.pinhole.y * p.y + (view.pinhole.w + 0.5) * p.z;
    var out: VertexOut;
    // NDC x = 2(u + 0.5)/W − 1, y = 1 − 2(v + 0.5)/H (row 0 on top). Reversed infinite z: ndc z = near / z,
    // 1 at the near plane and → 0 far away, so f32 depth keeps its precision at every distance.
    out.clip = vec4<f32>(2.0 * u / view.raster.x - p.z, p.z - 2.0 * v / view.raster.y, view.raster.z, p.z);
    out.face = face + 1u;
    return out;
}

@fragment
fn raster_fs(in: VertexOut) -> @location(0) u32 {
    return in.face;
}

@group(0) @binding(1) var faces: texture_2d<u32>;
// Three vertices per face, base frame, metres (w unused).
@group(0) @binding(2) var<storage, read> triangles: array<vec4<f32>>;
// Unit ray directions in the camera frame; w = 0: not traced.
@group(0) @binding(3) var<storage, read> rays: array<vec4<f32>>;
// Per ray: unit face normal in base facing the ray origin (xyz) and range along the ray (w; −1: miss).
@group(0) @binding(4) var<storage, read_write> hits: array<vec4<f32>>;
// Per ray: the face hit (0xffffffff: miss).
@group(0) @binding(5) var<storage, read_write> hit_faces: array<u32>;

const NO_FACE: u32 = 0xffffffffu;
// Slack on the barycentric tests, so a ray through a shared edge finds at least one of its two faces.
const BARYCENTRIC_SLACK: f32 = 1e-6;

// Möller–Trumbore from `origin` along the unit `dir` (the vertices are taken relative to the origin), double-sided
// like the ray caster. Returns the range along `dir`, or −1 when the ray misses the face.
fn intersect_from(face: u32, origin: vec3<f32>, dir: vec3<f32>) -> f32 {
    let a = triangles[3u * face].xyz - origin;
    let e1 = triangles[3u * face + 1u].xyz - origin - a;
    let e2 = triangles[3u * face + 2u].xyz - origin - a;
    let pv = cross(dir, e2);
    let det = dot(e1, pv);
    if (det == 0.0) {
        return -1.0;
    }
    let inv = 1.0 / det;
    let tv = -a;
    let b1 = dot(tv, pv) * inv;
    if (b1 < -BARYCENTRIC_SLACK || b1 > 1.0 + BARYCENTRIC_SLACK) {
        return -1.0;
    }
    let qv = cross(tv, e1);
    let b2 = dot(dir, qv) * inv;
    if (b2 < -BARYCENTRIC_SLACK || b1 + b2 > 1.0 + BARYCENTRIC_SLACK) {
        return -1.0;
    }
    return dot(e2, qv) * inv;
}

// The face stored at `texel` of the visibility buffer; NO_FACE where it holds none (0 − 1 wraps to it) or lies
// outside.
fn face_at(texel: vec2<i32>) -> u32 {
    let size = vec2<i32>(textureDimensions(faces));
    if (any(texel < vec2<i32>(0)) || any(texel >= size)) {
        return NO_FACE;
    }
    return textureLoad(faces, texel, 0).r - 1u;
}

// The nearest hit among the faces stored in the texels around `centre` (view.counts.z on each side).
struct Nearest {
    // Range along the ray, m (−1: none).
    t: f32,
    // The face, NO_FACE when the ray meets none of them.
    face: u32,
};

// The nearest of the faces stored around texel `centre` that the ray `origin + t·dir` (unit `dir`) meets
// within 0 ≤ t ≤ view.raster.w; ties (a ray through a shared edge) go to the lower face index.
fn nearest_around(centre: vec2<i32>, origin: vec3<f32>, dir: vec3<f32>) -> Nearest {
    var best = Nearest(-1.0, NO_FACE);
    var last = NO_FACE;
    let radius = i32(view.counts.z);
    for (var dj = -radius; dj <= radius; dj++) {
        for (var di = -radius; di <= radius; di++) {
            let face = face_at(centre + vec2<i32>(di, dj));
            // Neighbouring texels mostly hold the same face: test it once.
            if (face == NO_FACE || face == last) {
                continue;
            }
            last = face;
            let t = intersect_from(face, origin, dir);
            if (t < 0.0 || t > view.raster.w) {
                continue;
            }
            if (best.face == NO_FACE || t < best.t || (t == best.t && face < best.face)) {
                best = Nearest(t, face);
            }
        }
    }
    return best;
}

@compute @workgroup_size(64)
fn resolve(@builtin(global_invocation_id) gid: vec3<u32>) {
    let k = gid.x + gid.y * view.counts.y;
    if (k >= view.counts.x) {
        return;
    }
    let ray = rays[k];
    var best_t = -1.0;
    var best_face = NO_FACE;
    var dir = vec3<f32>(0.0, 0.0, 1.0);
    if (ray.w > 0.0 && ray.z > 0.0) {
        dir = view.rot0.xyz * ray.x + view.rot1.xyz * ray.y + view.rot2.xyz * ray.z;
        let u = view.pinhole.x * ray.x / ray.z + view.pinhole.z;
        let v = view.pinhole.y * ray.y / ray.z + view.pinhole.w;
        // Texels searched around the ray's pinhole position (see the Rust module doc).
        let nearest = nearest_around(vec2<i32>(i32(round(u)), i32(round(v))), view.origin.xyz, dir);
        best_t = nearest.t;
        best_face = nearest.face;
    }
    if (best_face == NO_FACE) {
        hits[k] = vec4<f32>(0.0, 0.0, 0.0, -1.0);
        hit_faces[k] = NO_FACE;
        return;
    }
    let a = triangles[3u * best_face].xyz;
    var n = normalize(cross(triangles[3u * best_face + 1u].xyz - a, triangles[3u * best_face + 2u].xyz - a));
    if (dot(n, dir) > 0.0) {
        n = -n;
    }
    hits[k] = vec4<f32>(n, best_t);
    hit_faces[k] = best_face;
}

// The sun view: rot0, rot1 span the plane across the sun, rot2 points away from the sun; `origin` is a point on
// the sun's side of the whole mesh; pinhole = (texels per metre, texels per metre, cx, cy); raster.z = the depth
// range (m) along rot2.
@vertex
fn sun_raster_vs(@location(0) position: vec3<f32>, @location(1) face: u32) -> VertexOut {
    let d = position - view.origin.xyz;
    let u = view.pinhole.x * dot(view.rot0.xyz, d) + view.pinhole.z;
    let v = view.pinhole.y * dot(view.rot1.xyz, d) + view.pinhole.w;
    var out: VertexOut;
    // Orthographic: ndc z = 1 nearest the sun, 0 at the far end of the range (the Greater test keeps the face
    // nearest the sun).
    out.clip = vec4<f32>(
        2.0 * (u + 0.5) / view.raster.x - 1.0,
        1.0 - 2.0 * (v + 0.5) / view.raster.y,
        clamp(1.0 - dot(view.rot2.xyz, d) / view.raster.z, 0.0, 1.0),
        1.0,
    );
    out.face = face + 1u;
    return out;
}

// Shadow-ray origins, base frame, metres; w = 0: not traced.
@group(0) @binding(6) var<storage, read> shadow_origins: array<vec4<f32>>;
// Per origin: 1 when a face lies towards the sun within raster.w metres, else 0.
@group(0) @binding(7) var<storage, read_write> shadow_occluded: array<u32>;

@compute @workgroup_size(64)
fn resolve_shadow(@builtin(global_invocation_id) gid: vec3<u32>) {
    let k = gid.x + gid.y * view.counts.y;
    if (k >= view.counts.x) {
        return;
    }
    let o = shadow_origins[k];
    var occluded = 0u;
    if (o.w > 0.0) {
        let to_sun = -view.rot2.xyz;
        let d = o.xyz - view.origin.xyz;
        let u = view.pinhole.x * dot(view.rot0.xyz, d) + view.pinhole.z;
        let v = view.pinhole.y * dot(view.rot1.xyz, d) + view.pinhole.w;
        // Any face met towards the sun within range shadows the origin.
        if (nearest_around(vec2<i32>(i32(round(u)), i32(round(v))), o.xyz, to_sun).face != NO_FACE) {
            occluded = 1u;
        }
    }
    shadow_occluded[k] = occluded;
}
