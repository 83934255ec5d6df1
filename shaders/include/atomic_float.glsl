// Float accumulation into a storage buffer from many invocations at once. Where the device has
// VK_EXT_shader_atomic_float (the host builds the `_fatomic` variant), a native atomicAdd; else
// a compare-and-swap loop on the float's bits, which needs only core 32-bit integer atomics.
// Declare the buffer's element type as ATOMIC_FLOAT_T and add with atomic_add_float(buf, i, v).
// Include right after the #version/#extension lines (it may enable an extension).
#ifndef VKDBA_ATOMIC_FLOAT_GLSL
#define VKDBA_ATOMIC_FLOAT_GLSL
#ifdef FLOAT_ATOMICS
#extension GL_EXT_shader_atomic_float : require
#define ATOMIC_FLOAT_T float
#define atomic_add_float(buf, i, v) atomicAdd(buf[i], (v))
#else
#define ATOMIC_FLOAT_T uint
#define atomic_add_float(buf, i, v)                                                            \
  {                                                                                            \
    uint o_ = buf[i], w_;                                                                      \
    do {                                                                                       \
      w_ = o_;                                                                                 \
      o_ = atomicCompSwap(buf[i], w_, floatBitsToUint(uintBitsToFloat(w_) + (v)));            \
    } while (o_ != w_);                                                                        \
  }
#endif
#endif
