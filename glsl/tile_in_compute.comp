#version 450
// One invocation per triangle (every triangle a point sprite can cover in every direction; the
// host selects them from a bound on their size): it places the corners once, then loops over a
// batch of directions. A footprint of at most mask_tiles tiles a side (most of them, in a dense
// mesh or a fine grid) is resolved here: each tile of its box tested exactly, the overlapped ones
// kept as a mask; one atomic then reserves room for all the triangle's entries of the batch,
// written after one header (tile_common.glsl). A wider footprint is listed for the rasteriser
// (tile_points.vert). Nothing is rasterised here.
//
// Why a compute dispatch: on a software rasteriser (llvmpipe) every vertex of a draw pays for
// fetch, clipping and primitive assembly, and the vertex stage runs on one thread, while compute
// work groups run on all of its threads. Why one atomic a batch, not one an entry: the appends'
// atomics, contended between cores, cost more than all the tests (measured on the 261k bunny).
// The frames come from a uniform block: its reads are the same for every lane, where a
// storage-buffer read is a per-lane gather.
#pragma include "tile_common.glsl"

layout(local_size_x = 64) in;

layout(std430, binding = 4) readonly buffer Selected { uint selected[]; };
// (triangle, direction) footprints wider than mask_tiles, for tile_points.vert; their count is
// the first field of the batch's indirect draw command, which draws them
layout(std430, binding = 7) coherent buffer WideDraw { uint wide_count; };
layout(std430, binding = 8) writeonly buffer Wide { uvec2 wide[]; };
uniform uint wide_capacity;   // the list never grows past it; the host sees the count and re-runs
uniform int mask_tiles;       // boxes up to this many tiles a side are resolved here (<= MASK_SIDE)

// the batch's frames, direction dir_base + k at index k (the host binds the batch's range)
const int BATCH_DIRECTIONS = 128;
layout(std140, binding = 0) uniform BatchFrames { DirectionFrame batch_frames[BATCH_DIRECTIONS]; };
uniform int dir_count;        // directions in this batch (<= BATCH_DIRECTIONS)
uniform uint selected_count;  // invocations past it (the last group's tail) do nothing

void main() {
    // a 2D grid of groups: one dimension holds at most 65535 of them
    uint index = (gl_WorkGroupID.y * gl_NumWorkGroups.x + gl_WorkGroupID.x) * gl_WorkGroupSize.x
                 + gl_LocalInvocationID.x;
    if (index >= selected_count) return;
    uint t = selected[index];
    mat4 pose = poses[pose_of[t]];
    vec3 w0 = placed_corner(t, 0, pose);
    vec3 w1 = placed_corner(t, 1, pose);
    vec3 w2 = placed_corner(t, 2, pose);
    // per direction of the batch: the overlapped tiles of its box, as a mask, and the box corner
    uvec2 masks[BATCH_DIRECTIONS];
    uint box_corner[BATCH_DIRECTIONS];
    uint total = 0u;
    int mask_limit = min(mask_tiles, MASK_SIDE);   // a mask never holds more than 8x8 tiles
    for (int k = 0; k < dir_count; ++k) {
        DirectionFrame f = batch_frames[k];
        vec2 pa = to_tile(f, w0);
        vec2 pb = to_tile(f, w1);
        vec2 pc = to_tile(f, w2);
        vec2 lo, hi;
        tile_box(pa, pb, pc, f.slack.xy, lo, hi);
        if (any(greaterThanEqual(hi - lo, vec2(mask_limit))) && all(lessThanEqual(lo, hi))) {
            // too wide for a mask here: listed for the rasteriser
            uint w = atomicAdd(wide_count, 1u);
            if (w < wide_capacity) wide[w] = uvec2(t, uint(dir_base + k));
            masks[k] = uvec2(0u);
        } else {
            masks[k] = overlap_mask(lo, hi, pa, pb, pc, f.slack.xy);
        }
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
}
