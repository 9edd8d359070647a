#version 450
// One point sprite per (triangle, direction): a square of whole tiles that holds the projected
// triangle's widened bounding box; footprints wider than the largest point go to
// tile_triangles.vert instead (the host sorts triangles between the two).
// Footprints of at most `vertex_tiles` x `vertex_tiles` tiles are resolved here instead, with the
// same exact test and append as the fragment stage, and the point is dropped: on a software
// rasteriser (llvmpipe) setting up a point costs far more than testing a few tiles. 0 disables
// this, sending every footprint through the rasteriser.
//
// The triangle (one vertex of an indexed draw: gl_VertexID is its id) and the direction (one
// instance) arrive as vertex attributes rather than pulled from storage buffers: llvmpipe fetches
// attributes in bulk, while every storage-buffer read is a per-lane gather (the pass ran ~25% faster).
#pragma include "tile_common.glsl"

in vec3 corner0;      // the triangle's corners in its mesh's frame
in vec3 corner1;
in vec3 corner2;
in uint pose_index;   // its mesh's pose
in vec4 frame_e1;     // the direction's DirectionFrame, one per instance
in vec4 frame_e2;
in vec4 frame_grid;
in vec2 frame_slack;
in int frame_dir;

flat out vec2 pa;
flat out vec2 pb;
flat out vec2 pc;
flat out vec2 slack;
flat out uint tri_id;
flat out int dir;

uniform int vertex_tiles;

void main() {
    uint t = uint(gl_VertexID);
    dir = frame_dir;
    DirectionFrame f = DirectionFrame(frame_e1, frame_e2, frame_grid, vec4(frame_slack, 0.0, 0.0));
    mat4 pose = poses[pose_index];
    pa = to_tile(f, (pose * vec4(corner0, 1.0)).xyz);
    pb = to_tile(f, (pose * vec4(corner1, 1.0)).xyz);
    pc = to_tile(f, (pose * vec4(corner2, 1.0)).xyz);
    slack = frame_slack;
    tri_id = t;
    vec2 lo, hi;
    tile_box(pa, pb, pc, slack, lo, hi);
    float side = max(hi.x - lo.x, hi.y - lo.y) + 1.0;
    if (side <= float(vertex_tiles) || any(lessThan(hi, lo))) {   // (an empty box: beside the grid)
        append_overlapped(dir, lo, hi, pa, pb, pc, slack, t);
        gl_Position = vec4(2.0, 2.0, 2.0, 1.0);   // outside the clip volume: no fragments
        gl_PointSize = 1.0;
        return;
    }
    // keep the square inside the direction's n x n cell of the atlas: a point is clipped by its
    // centre, so a centre past the atlas edge would lose the whole footprint
    lo = min(lo, vec2(float(n) - side));
    vec2 centre = vec2(atlas_offset(dir - dir_base)) + lo + 0.5 * side;
    gl_Position = vec4(centre / atlas_px * 2.0 - 1.0, 0.0, 1.0);
    gl_PointSize = side;
}
