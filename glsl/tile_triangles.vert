#version 450
// One covering triangle per (triangle, direction) for footprints too wide for a point sprite:
// the right triangle with legs twice the widened tile box holds every tile centre of the box
// strictly inside, so the rasteriser produces a fragment for each of those tiles whatever its
// fill rules; tile_append.frag then keeps exactly the tiles the triangle touches.
#pragma include "tile_common.glsl"

// vertex pulling: the three vertices of a covering triangle each need all three corners
layout(std430, binding = 4) readonly buffer Selected { uint selected[]; };

flat out vec2 pa;
flat out vec2 pb;
flat out vec2 pc;
flat out vec2 slack;
flat out uint tri_id;
flat out int dir;

void main() {
    uint t = selected[gl_VertexID / 3];
    int which = gl_VertexID % 3;
    int local_dir = gl_InstanceID;
    dir = dir_base + local_dir;
    DirectionFrame f = frames[dir];
    project_triangle(t, f, pa, pb, pc);
    slack = f.slack.xy;
    tri_id = t;
    vec2 lo, hi;
    tile_box(pa, pb, pc, slack, lo, hi);
    vec2 legs = max(2.0 * (hi - lo + 1.0), 0.0);   // 0: beside the grid, nothing to cover
    vec2 p = vec2(atlas_offset(local_dir)) + lo;
    if (which == 1) p.x += legs.x;
    if (which == 2) p.y += legs.y;
    gl_Position = vec4(p / atlas_px * 2.0 - 1.0, 0.0, 1.0);
}
