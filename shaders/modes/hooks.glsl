// Each mode plugs three hooks into the skeleton's march (common/march.glsl):
//   bool mode_begin(out RayState s, float v, vec3 p)             the sample at the entry point
//   bool mode_segment(inout RayState s, float v, vec3 p, float len) the sample closing a segment of
//                                                                  WORLD length len (the last one shorter)
//   vec4 mode_end(RayState s, float ray_length)                    the pixel: (linear rgb, alpha)
// A hook returns false to end the march early. Only the selected mode is compiled. What a mode may
// skip over is common/bricks.glsl's brick_skippable. A mode that defines MODE_PAUSES 1 also has
//   bool mode_resume(inout RayState s)   after a hook returned false: whether the march goes on (from
//                                        the next sample); called once per chunk, out of the sample loop
// With LABELS, MIP, MinIP and the isosurface also have mode_in_domain / mode_segment_unmasked (the
// march's chunks no mask can reach, common/march.glsl).
#if MODE == MODE_COMPOSITE
#include "modes/composite.glsl"
#elif MODE == MODE_MIP || MODE == MODE_MINIP
#include "modes/extremum.glsl"
#elif MODE == MODE_AVERAGE
#include "modes/average.glsl"
#elif MODE == MODE_ISOSURFACE
#include "modes/isosurface.glsl"
#else
#error "unknown MODE"
#endif
#ifndef MODE_PAUSES
#define MODE_PAUSES 0
#endif
