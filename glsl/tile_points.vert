#version 450
// One point sprite per (triangle, direction) that tile_in_compute.comp listed as too wide for a
// mask: a square of whole tiles that holds the projected triangle's widened bounding box, drawn
// by the batch's indirect command whose count the compute pass wrote. Footprints of at most
// `vertex_tiles` x `vertex_tiles` tiles are resolved here instead, with the same exact test and
// append as the fragment stage, and the point is dropped: on a software rasteriser (llvmpipe)
// setting up a point costs far more than testing a few tiles. 0 disables this, sending every
// footprint through the rasteriser.
#pragma include "tile_common.glsl"

layout(std430, binding = 8) readonly buffer Wide { uvec2 wide[]; };   // (triangle, direction)
uniform uint wide_capacity;   // items past it were never written (the host re-runs the pass)

flat out vec2 pa;
flat out vec2 pb;
flat out vec2 pc;
flat out vec2 slack;
flat out uint tri_id;
flat out int dir;

uniform int vertex_tiles;

void drop() {
    gl_Position = vec4(2.0, 2.0, 2.0, 1.0);   // outside the clip volume: no fragments
    gl_PointSize = 1.0;
}

void main() {
    if (uint(gl_VertexID) >= wide_capacity) {
        drop();
        return;
    }
    uvec2 item = wide[gl_VertexID];
    uint t = item.x;
    dir = int(item.y);
    DirectionFrame f = frames[dir];
    project_triangle(t, f, pa, pb, pc);
    slack = f.slack.xy;
    tri_id = t;
    vec2 lo, hi;
    tile_box(pa, pb, pc, slack, lo, hi);
    float side = max(hi.x - lo.x, hi.y - lo.y) + 1.0;
    if (side <= float(vertex_tiles) || any(lessThan(hi, lo))) {   // (an empty box: beside the grid)
        append_overlapped(dir, lo, hi, pa, pb, pc, slack, t);
        drop();
        return;
    }
    // keep the square inside the direction's n x n cell of the atlas: a point is clipped by its
    // centre, so a centre past the atlas edge would lose the whole footprint
    lo = min(lo, vec2(float(n) - side));
    vec2 centre = vec2(atlas_offset(dir - dir_base)) + lo + 0.5 * side;
    gl_Position = vec4(centre / atlas_px * 2.0 - 1.0, 0.0, 1.0);
    gl_PointSize = side;
}
