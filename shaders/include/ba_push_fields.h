// The BA layer's push constants, one field a line in their order: the one definition that
// shaders/include/ba_push.glsl (the GLSL block) and kernels/ba.cpp (the C++ struct) expand, so
// the two layouts cannot drift apart. Every field is 4 bytes, so both layouts are packed.
BA_PUSH_FIELD(uint, H)           // level size
BA_PUSH_FIELD(uint, W)
BA_PUSH_FIELD(uint, C)           // channels
BA_PUSH_FIELD(uint, G)           // workgroups per batch element
BA_PUSH_FIELD(float, sx)         // level size / input size (intrinsics scale)
BA_PUSH_FIELD(float, sy)
BA_PUSH_FIELD(float, z_min)
BA_PUSH_FIELD(float, eps)
BA_PUSH_FIELD(float, tau)
BA_PUSH_FIELD(float, lambda_min)
BA_PUSH_FIELD(float, mu)
BA_PUSH_FIELD(uint, flags)       // 1: bounded step, 2: stop-gradient through J
BA_PUSH_FIELD(uint, k)           // this step
BA_PUSH_FIELD(uint, iters)       // steps per level (lambda is [B, iters])
BA_PUSH_FIELD(uint, B)
BA_PUSH_FIELD(uint, b0)          // first batch element of this dispatch (fg / gfg views start there)
