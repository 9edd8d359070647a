// Shared declarations of the tiler's shaders (textually included by vlfgl.tiling.gl).
// A triangle's corners are in its mesh's own frame, placed by poses[k] (which already subtracts
// the field's centre, so that float32 works on small numbers); the static meshes use pose 0, the
// identity.
struct DirectionFrame {
    vec4 e1;      // xyz: first axis of the direction's tile plane
    vec4 e2;      // xyz: second axis
    vec4 grid;    // u0, w0 (corner of tile (0,0)), tiles per world unit along e1, e2
    vec4 slack;   // x, y: widening of every tile in tile units, covering float32 error
};
layout(std430, binding = 0) readonly buffer Corners { float corners[]; };   // 9 per triangle
layout(std430, binding = 1) readonly buffer Frames { DirectionFrame frames[]; };
layout(std430, binding = 2) readonly buffer Poses { mat4 poses[]; };
layout(std430, binding = 3) readonly buffer PoseOf { uint pose_of[]; };

uniform int n;            // tiles per side
uniform int dir_base;     // first direction of this draw: direction d owns atlas cell d - dir_base
uniform int atlas_cols;   // directions per atlas row
uniform vec2 atlas_px;    // atlas size in pixels (one pixel per tile)

// corner k of triangle t, placed by its mesh's pose (poses[pose_of[t]])
vec3 placed_corner(uint t, int k, mat4 pose) {
    uint b = 9u * t + 3u * uint(k);
    return (pose * vec4(corners[b], corners[b + 1u], corners[b + 2u], 1.0)).xyz;
}

vec2 to_tile(DirectionFrame f, vec3 p) {
    return (vec2(dot(f.e1.xyz, p), dot(f.e2.xyz, p)) - f.grid.xy) * f.grid.zw;
}

// triangle t's corners in the tile coordinates of frame f (the per-vertex draws' placement)
void project_triangle(uint t, DirectionFrame f, out vec2 a, out vec2 b, out vec2 c) {
    mat4 pose = poses[pose_of[t]];
    a = to_tile(f, placed_corner(t, 0, pose));
    b = to_tile(f, placed_corner(t, 1, pose));
    c = to_tile(f, placed_corner(t, 2, pose));
}

// The tiles of the triangle's bounding box widened by slack, cut to the grid: corners lo and hi
// (inclusive, whole numbers); lo > hi along an axis where the triangle lies beside the grid.
void tile_box(vec2 a, vec2 b, vec2 c, vec2 slack, out vec2 lo, out vec2 hi) {
    lo = max(floor(min(min(a, b), c) - slack), 0.0);
    hi = min(floor(max(max(a, b), c) + slack), float(n - 1));
}

ivec2 atlas_offset(int local_dir) {
    return ivec2(local_dir % atlas_cols, local_dir / atlas_cols) * n;
}

// ---- the exact overlap test and the append, shared by the vertex and fragment stages ----
// The entries go out as one stream of 32-bit words: a triangle's header (ENTRY_TRIANGLE | its
// id) followed by the tile keys, (direction * n + row) * n + column, of the entries that follow
// it. Keys are below 2^31 (the host refuses bigger grids), so the top bit tells the two apart.
// One header a run of keys: a triangle's entries cost one word each, not two.
uniform uint capacity;    // words
layout(std430, binding = 5) coherent buffer Counter { uint appended; };   // words
layout(std430, binding = 6) writeonly buffer Entries { uint entry_words[]; };
const uint ENTRY_TRIANGLE = 0x80000000u;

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
void write_word(uint slot, uint word) {
    if (slot < capacity) entry_words[slot] = word;
}

// one entry on its own: a header and a key
void append(int dir, ivec2 tile, uint tri) {
    uint slot = atomicAdd(appended, 2u);
    write_word(slot, ENTRY_TRIANGLE | tri);
    write_word(slot + 1u, uint((dir * n + tile.y) * n + tile.x));
}

// A footprint one tile wide or one tile high needs no test: the triangle lies inside that widened
// column (row) and, being connected, reaches every tile of its box along it, so the exact test
// would keep them all. Most footprints of a dense mesh are such. (The box before it is cut to the
// grid: a cut box may be one tile wide while the triangle is not.)
bool footprint_is_a_line(vec2 a, vec2 b, vec2 c, vec2 slack) {
    bvec2 one = equal(floor(min(min(a, b), c) - slack), floor(max(max(a, b), c) + slack));
    return one.x || one.y;
}

// Append every tile of the box [lo, hi] (from tile_box) that the triangle overlaps: what the
// vertex stage does for a footprint small enough to test there.
void append_overlapped(int dir, vec2 lo, vec2 hi, vec2 a, vec2 b, vec2 c, vec2 slack, uint tri) {
    bool every = footprint_is_a_line(a, b, c, slack);
    for (int y = int(lo.y); y <= int(hi.y); ++y)
        for (int x = int(lo.x); x <= int(hi.x); ++x)
            if (every || overlaps(ivec2(x, y), a, b, c, slack)) append(dir, ivec2(x, y), tri);
}

// The tiles of a box at most MASK_SIDE x MASK_SIDE that the triangle overlaps, as 64 bits:
// bit MASK_SIDE * (y - lo.y) + (x - lo.x), rows 0-3 in .x, rows 4-7 in .y.
const int MASK_SIDE = 8;
uvec2 overlap_mask(vec2 lo, vec2 hi, vec2 a, vec2 b, vec2 c, vec2 slack) {
    if (any(lessThan(hi, lo))) return uvec2(0u);      // beside the grid
    ivec2 first = ivec2(lo);
    ivec2 size = ivec2(hi) - first + 1;
    uint row = (1u << uint(size.x)) - 1u;
    bool every = footprint_is_a_line(a, b, c, slack);
    uvec2 mask = uvec2(0u);
    for (int y = 0; y < size.y; ++y) {
        uint bits = row;
        if (!every) {
            bits = 0u;
            for (int x = 0; x < size.x; ++x)
                if (overlaps(first + ivec2(x, y), a, b, c, slack)) bits |= 1u << uint(x);
        }
        if (y < 4) mask.x |= bits << uint(MASK_SIDE * y);
        else mask.y |= bits << uint(MASK_SIDE * (y - 4));
    }
    return mask;
}

// Write the keys of the mask's tiles (key: that of the box's first tile) from `slot` on; returns
// the next slot.
uint write_mask(uvec2 mask, uint key, uint slot) {
    for (int word = 0; word < 2; ++word) {
        uint bits = word == 0 ? mask.x : mask.y;
        while (bits != 0u) {
            int bit = findLSB(bits) + 32 * word;
            bits &= bits - 1u;
            write_word(slot++, key + uint((bit / MASK_SIDE) * n + bit % MASK_SIDE));
        }
    }
    return slot;
}
