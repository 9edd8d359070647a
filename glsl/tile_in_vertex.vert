#version 450
// One invocation per triangle whose footprint is small in every direction (the host selects them
// from a bound on their size): it places the corners once, then loops over a batch of directions,
// testing each tile of the footprint's box exactly and appending the ones the triangle overlaps.
// Nothing is rasterised (the draw runs with GL_RASTERIZER_DISCARD).
//
// Why a loop rather than one vertex per (triangle, direction) as in tile_points.vert: on a
// software rasteriser (llvmpipe) every vertex pays for fetch, clipping and primitive assembly,
// which cost more than projecting three corners; a loop pays them once per triangle. The frames
// come from a uniform block: its reads are the same for every lane, where a storage-buffer read
// is a per-lane gather (the looped pass ran ~15% faster so).
#pragma include "tile_common.glsl"

in vec3 corner0;      // the triangle's corners in its mesh's frame
in vec3 corner1;
in vec3 corner2;
in uint pose_index;   // its mesh's pose

// the batch's frames, direction dir_base + k at index k (the host binds the batch's range)
const int BATCH_DIRECTIONS = 128;
layout(std140, binding = 0) uniform BatchFrames { DirectionFrame batch_frames[BATCH_DIRECTIONS]; };
uniform int dir_count;    // directions in this batch (<= BATCH_DIRECTIONS)

void main() {
    uint t = uint(gl_VertexID);
    mat4 pose = poses[pose_index];
    vec3 w0 = (pose * vec4(corner0, 1.0)).xyz;
    vec3 w1 = (pose * vec4(corner1, 1.0)).xyz;
    vec3 w2 = (pose * vec4(corner2, 1.0)).xyz;
    for (int k = 0; k < dir_count; ++k) {
        DirectionFrame f = batch_frames[k];
        vec2 pa = to_tile(f, w0);
        vec2 pb = to_tile(f, w1);
        vec2 pc = to_tile(f, w2);
        vec2 slack = f.slack.xy;
        vec2 lo, hi;
        tile_box(pa, pb, pc, slack, lo, hi);
        append_overlapped(dir_base + k, lo, hi, pa, pb, pc, slack, t);
    }
    gl_Position = vec4(2.0, 2.0, 2.0, 1.0);   // no primitive is wanted (and none is rasterised)
    gl_PointSize = 1.0;
}
