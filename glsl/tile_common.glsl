// Shared declarations of the tiler's shaders (textually included by vlfgl.tiling.gl).
// A triangle's corners are in its mesh's own frame, placed by poses[k] (which already subtracts
// the field's centre, so that float32 works on small numbers); the static meshes use pose 0, the
// identity.
struct DirectionFrame {
    vec4 e1;      // xyz: first axis of the direction's tile plane
    vec4 e2;      // xyz: second axis
    vec4 grid;    // u0, w0 (corner of tile (0,0)), tiles per world unit along e1, e2
    vec4 slack;   // x, y: widening of every tile in tile units, covering float32 error;
                  // z: the direction's index (int bits; read as an attribute by tile_points.vert)
};
layout(std430, binding = 2) readonly buffer Poses { mat4 poses[]; };

uniform int n;            // tiles per side
uniform int dir_base;     // first direction of this draw: direction d owns atlas cell d - dir_base
uniform int atlas_cols;   // directions per atlas row
uniform vec2 atlas_px;    // atlas size in pixels (one pixel per tile)

vec2 to_tile(DirectionFrame f, vec3 p) {
    return (vec2(dot(f.e1.xyz, p), dot(f.e2.xyz, p)) - f.grid.xy) * f.grid.zw;
}

// The tiles of the triangle's bounding box widened by slack, clamped to the grid: corners lo and
// hi (inclusive, whole numbers).
void tile_box(vec2 a, vec2 b, vec2 c, vec2 slack, out vec2 lo, out vec2 hi) {
    lo = clamp(floor(min(min(a, b), c) - slack), 0.0, float(n - 1));
    hi = clamp(floor(max(max(a, b), c) + slack), 0.0, float(n - 1));
}

ivec2 atlas_offset(int local_dir) {
    return ivec2(local_dir % atlas_cols, local_dir / atlas_cols) * n;
}

// ---- the exact overlap test and the append, shared by the vertex and fragment stages ----
uniform uint capacity;
layout(std430, binding = 5) coherent buffer Counter { uint appended; };
layout(std430, binding = 6) writeonly buffer Pairs { uvec2 pairs[]; };   // (tile key, triangle)

// Is the triangle (a, b, c) apart from the box (centre, half_size) along the normal of `edge`?
// Orientation-free, so slivers and degenerate triangles are handled like any other.
bool separated(vec2 edge, vec2 a, vec2 b, vec2 c, vec2 centre, vec2 half_size) {
    vec2 axis = vec2(-edge.y, edge.x);
    float ta = dot(axis, a), tb = dot(axis, b), tc = dot(axis, c);
    float sc = dot(axis, centre);
    float sr = abs(axis.x) * half_size.x + abs(axis.y) * half_size.y;
    return min(min(ta, tb), tc) > sc + sr || max(max(ta, tb), tc) < sc - sr;
}

// Separating axes: the square's two (a box test) and the triangle's three edge normals.
bool overlaps(ivec2 tile, vec2 a, vec2 b, vec2 c, vec2 slack) {
    vec2 lo = vec2(tile) - slack;
    vec2 hi = vec2(tile) + 1.0 + slack;
    if (any(greaterThan(min(min(a, b), c), hi)) || any(lessThan(max(max(a, b), c), lo))) return false;
    vec2 centre = 0.5 * (lo + hi);
    vec2 half_size = 0.5 * (hi - lo);
    return !(separated(b - a, a, b, c, centre, half_size) || separated(c - b, a, b, c, centre, half_size) ||
             separated(a - c, a, b, c, centre, half_size));
}

// The append never writes past `capacity`, but the counter still counts: the host sees the
// overflow and re-runs the pass with room, so nothing is ever truncated.
void append(int dir, ivec2 tile, uint tri) {
    uint slot = atomicAdd(appended, 1u);
    if (slot < capacity) pairs[slot] = uvec2(uint((dir * n + tile.y) * n + tile.x), tri);
}

// Append every tile of the box [lo, hi] (from tile_box) that the triangle overlaps: what the
// vertex stage does for a footprint small enough to test there.
void append_overlapped(int dir, vec2 lo, vec2 hi, vec2 a, vec2 b, vec2 c, vec2 slack, uint tri) {
    for (int y = int(lo.y); y <= int(hi.y); ++y)
        for (int x = int(lo.x); x <= int(hi.x); ++x)
            if (overlaps(ivec2(x, y), a, b, c, slack)) append(dir, ivec2(x, y), tri);
}
