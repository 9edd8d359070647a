#version 450
// One invocation per triangle whose footprint is small in every direction (the host selects them
// from a bound on their size): it places the corners once, then loops over a batch of directions,
// testing each tile of the footprint's box exactly; one atomic reserves room for all the
// triangle's entries of the batch, written after one header (tile_common.glsl). Nothing is
// rasterised.
//
// Why a compute dispatch: on a software rasteriser (llvmpipe) every vertex of a draw pays for
// fetch, clipping and primitive assembly, and the vertex stage runs on one thread, while compute
// work groups run on all of its threads. Why one atomic a batch, not one an entry: the appends'
// atomics, contended between cores, cost more than all the tests (measured on the 261k bunny).
// The frames come from a uniform block: its reads are the same for every lane, where a
// storage-buffer read is a per-lane gather.
#pragma include "tile_common.glsl"

layout(local_size_x = 64) in;

layout(std430, binding = 0) readonly buffer Corners { float corners[]; };   // 9 per triangle
layout(std430, binding = 3) readonly buffer PoseOf { uint pose_of[]; };
layout(std430, binding = 4) readonly buffer Selected { uint selected[]; };

// the batch's frames, direction dir_base + k at index k (the host binds the batch's range)
const int BATCH_DIRECTIONS = 128;
layout(std140, binding = 0) uniform BatchFrames { DirectionFrame batch_frames[BATCH_DIRECTIONS]; };
uniform int dir_count;        // directions in this batch (<= BATCH_DIRECTIONS)
uniform uint selected_count;  // invocations past it (the last group's tail) do nothing

vec3 corner(uint t, int k, mat4 pose) {
    uint b = 9u * t + 3u * uint(k);
    return (pose * vec4(corners[b], corners[b + 1u], corners[b + 2u], 1.0)).xyz;
}

void main() {
    // a 2D grid of groups: one dimension holds at most 65535 of them
    uint index = (gl_WorkGroupID.y * gl_NumWorkGroups.x + gl_WorkGroupID.x) * gl_WorkGroupSize.x
                 + gl_LocalInvocationID.x;
    if (index >= selected_count) return;
    uint t = selected[index];
    mat4 pose = poses[pose_of[t]];
    vec3 w0 = corner(t, 0, pose);
    vec3 w1 = corner(t, 1, pose);
    vec3 w2 = corner(t, 2, pose);
    // per direction of the batch: the overlapped tiles of its box, as a mask, and the box corner
    uvec2 masks[BATCH_DIRECTIONS];
    uint box_corner[BATCH_DIRECTIONS];
    uint total = 0u;
    bool any_wide = false;
    for (int k = 0; k < dir_count; ++k) {
        DirectionFrame f = batch_frames[k];
        vec2 pa = to_tile(f, w0);
        vec2 pb = to_tile(f, w1);
        vec2 pc = to_tile(f, w2);
        vec2 lo, hi;
        tile_box(pa, pb, pc, f.slack.xy, lo, hi);
        // (the host's size bound keeps every box within a mask; one that is not is appended
        // tile by tile after the loop, out of the way of this one)
        bool wide = any(greaterThanEqual(hi - lo, vec2(MASK_SIDE)));
        any_wide = any_wide || wide;
        masks[k] = wide ? uvec2(0u) : overlap_mask(lo, hi, pa, pb, pc, f.slack.xy);
        box_corner[k] = uint(lo.x) | (uint(lo.y) << 16);
        total += uint(bitCount(masks[k].x) + bitCount(masks[k].y));
    }
    if (total > 0u) {
        // the batch's entries of this triangle: its header, then their keys
        uint slot = atomicAdd(appended, total + 1u);
        write_word(slot++, ENTRY_TRIANGLE | t);
        for (int k = 0; k < dir_count; ++k) {
            uint key = uint(((dir_base + k) * n + int(box_corner[k] >> 16)) * n + int(box_corner[k] & 0xFFFFu));
            slot = write_mask(masks[k], key, slot);
        }
    }
    if (any_wide) {
        for (int k = 0; k < dir_count; ++k) {
            DirectionFrame f = batch_frames[k];
            vec2 pa = to_tile(f, w0);
            vec2 pb = to_tile(f, w1);
            vec2 pc = to_tile(f, w2);
            vec2 lo, hi;
            tile_box(pa, pb, pc, f.slack.xy, lo, hi);
            if (any(greaterThanEqual(hi - lo, vec2(MASK_SIDE))))
                append_overlapped(dir_base + k, lo, hi, pa, pb, pc, f.slack.xy, t);
        }
    }
}
