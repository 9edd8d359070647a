#version 450
// Conservative coverage, built by hand (llvmpipe has no conservative-raster extension): the
// primitive drawn covers the whole tile box, and this shader keeps a tile only if the projected
// triangle overlaps the tile square widened by `slack` (separating axes: the square's two axes
// and the triangle's three edge normals; exact for slivers and degenerate triangles alike).
// Kept (tile, triangle) pairs are appended with one atomic per fragment. The append never
// writes past `capacity`, but the counter still counts: the host sees the overflow and re-runs
// the pass with room, so nothing is ever truncated.
#pragma include "tile_common.glsl"

flat in vec2 pa;
flat in vec2 pb;
flat in vec2 pc;
flat in vec2 slack;
flat in uint tri_id;
flat in int dir;

uniform uint capacity;
layout(std430, binding = 5) coherent buffer Counter { uint appended; };
layout(std430, binding = 6) writeonly buffer Pairs { uvec2 pairs[]; };   // (tile key, triangle)

bool separated(vec2 edge, vec2 centre, vec2 half_size) {
    vec2 axis = vec2(-edge.y, edge.x);
    float ta = dot(axis, pa), tb = dot(axis, pb), tc = dot(axis, pc);
    float sc = dot(axis, centre);
    float sr = abs(axis.x) * half_size.x + abs(axis.y) * half_size.y;
    return min(min(ta, tb), tc) > sc + sr || max(max(ta, tb), tc) < sc - sr;
}

void main() {
    int local_dir = dir - dir_base;
    ivec2 tile = ivec2(gl_FragCoord.xy) - atlas_offset(local_dir);
    if (any(lessThan(tile, ivec2(0))) || any(greaterThanEqual(tile, ivec2(n)))) discard;
    vec2 lo = vec2(tile) - slack;
    vec2 hi = vec2(tile) + 1.0 + slack;
    if (any(greaterThan(min(min(pa, pb), pc), hi)) || any(lessThan(max(max(pa, pb), pc), lo))) discard;
    vec2 centre = 0.5 * (lo + hi);
    vec2 half_size = 0.5 * (hi - lo);
    if (separated(pb - pa, centre, half_size) || separated(pc - pb, centre, half_size) ||
        separated(pa - pc, centre, half_size)) discard;
    uint slot = atomicAdd(appended, 1u);
    if (slot < capacity) {
        pairs[slot] = uvec2(uint((dir * n + tile.y) * n + tile.x), tri_id);
    }
}
