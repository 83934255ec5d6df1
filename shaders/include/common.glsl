// Shared helpers for every kernel.
#ifndef VKDBA_COMMON_GLSL
#define VKDBA_COMMON_GLSL

// Linear invocation index of a 1-D range folded into x and y (see groups_1d on the host).
// A macro, not a function: gl_WorkGroupSize is only known after the shader's layout line,
// which may come after this include.
#define linear_id() \
  ((gl_WorkGroupID.y * gl_NumWorkGroups.x + gl_WorkGroupID.x) * gl_WorkGroupSize.x + gl_LocalInvocationID.x)

const float FLT_BIG = 3.402823e38;

#endif
