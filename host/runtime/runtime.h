#pragma once
// The host runtime in one include: device, tensors, arena, pipelines, recorder, profiler.
#include "host/common/error.h"
#include "host/runtime/device.h"
#include "host/runtime/pipeline.h"
#include "host/runtime/profiler.h"
#include "host/runtime/recorder.h"
#include "host/runtime/split.h"
#include "host/runtime/tensor.h"
