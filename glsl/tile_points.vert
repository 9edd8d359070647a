#version 450
// One point sprite per (triangle, direction): a square of whole tiles that holds the projected
// triangle's widened bounding box; footprints wider than the largest point go to
// tile_triangles.vert instead (the host sorts triangles between the two).
// Footprints of at most `vertex_tiles` x `vertex_tiles` tiles are resolved here instead, with the
// same exact test and append as the fragment stage, and the point is dropped: on a software
// rasteriser (llvmpipe) setting up a point costs far more than testing a few tiles. 0 disables
// this, sending every footprint through the rasteriser.
#pragma include "tile_common.glsl"

flat out vec2 pa;
flat out vec2 pb;
flat out vec2 pc;
flat out vec2 slack;
flat out uint tri_id;
flat out int dir;

uniform int vertex_tiles;

void main() {
    uint t = selected[gl_VertexID];
    int local_dir = gl_InstanceID;
    dir = dir_base + local_dir;
    DirectionFrame f = frames[dir];
    pa = to_tile(f, corner(t, 0));
    pb = to_tile(f, corner(t, 1));
    pc = to_tile(f, corner(t, 2));
    slack = f.slack.xy;
    tri_id = t;
    vec2 lo = clamp(floor(min(min(pa, pb), pc) - slack), 0.0, float(n - 1));
    vec2 hi = clamp(floor(max(max(pa, pb), pc) + slack), 0.0, float(n - 1));
    float side = max(hi.x - lo.x, hi.y - lo.y) + 1.0;
    if (side <= float(vertex_tiles)) {
        for (int y = int(lo.y); y <= int(hi.y); ++y)
            for (int x = int(lo.x); x <= int(hi.x); ++x)
                if (overlaps(ivec2(x, y), pa, pb, pc, slack)) append(dir, ivec2(x, y), t);
        gl_Position = vec4(2.0, 2.0, 2.0, 1.0);   // outside the clip volume: no fragments
        gl_PointSize = 1.0;
        return;
    }
    // keep the square inside the direction's n x n cell of the atlas: a point is clipped by its
    // centre, so a centre past the atlas edge would lose the whole footprint
    lo = min(lo, vec2(float(n) - side));
    vec2 centre = vec2(atlas_offset(local_dir)) + lo + 0.5 * side;
    gl_Position = vec4(centre / atlas_px * 2.0 - 1.0, 0.0, 1.0);
    gl_PointSize = side;
}
