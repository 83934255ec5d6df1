cmake_minimum_required(VERSION 3.20)
project(vkdba LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()
set(CMAKE_CXX_FLAGS_RELEASE "-O2")

find_package(Vulkan REQUIRED)
find_package(Threads REQUIRED)
find_package(Eigen3 REQUIRED NO_MODULE)
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs video videoio)
find_package(nlohmann_json REQUIRED)
find_package(GTest REQUIRED)
find_program(GLSLANG glslangValidator REQUIRED)
find_program(SPIRV_VAL spirv-val REQUIRED)

# Warnings apply to our code only (third-party headers are SYSTEM includes).
set(VKDBA_WARNINGS -Wall -Wextra -Wpedantic -Wno-missing-field-initializers)

include(cmake/shaders.cmake)
vkdba_add_shaders(${CMAKE_SOURCE_DIR}/shaders vkdba_shaders)

# One static library per source folder; each folder's .cpp files are globbed so a new op or
# module is a new file, not a CMake edit.
function(vkdba_folder_library name)
  cmake_parse_arguments(A "" "" "DIRS;DEPS;INCLUDES" ${ARGN})
  set(srcs)
  foreach(d ${A_DIRS})
    file(GLOB_RECURSE s CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/${d}/*.cpp)
    list(APPEND srcs ${s})
  endforeach()
  # -DVKDBA_ONLY="basic|conv2d" keeps only matching kernels/ files: a developer can build one op
  # family while another is half-written in the same checkout.
  if(VKDBA_ONLY AND name STREQUAL "vkdba_kernels")
    list(FILTER srcs INCLUDE REGEX "/kernels/(${VKDBA_ONLY})[^/]*\\.cpp$")
  endif()
  if(NOT srcs)
    add_library(${name} INTERFACE)
    target_link_libraries(${name} INTERFACE ${A_DEPS})
    target_include_directories(${name} SYSTEM INTERFACE ${A_INCLUDES})
    return()
  endif()
  add_library(${name} STATIC ${srcs})
  target_include_directories(${name} PUBLIC ${CMAKE_SOURCE_DIR})
  target_compile_options(${name} PRIVATE ${VKDBA_WARNINGS})
  target_link_libraries(${name} PUBLIC ${A_DEPS})
  target_include_directories(${name} SYSTEM PUBLIC ${A_INCLUDES})
endfunction()

vkdba_folder_library(vkdba_common DIRS host/common DEPS nlohmann_json::nlohmann_json Threads::Threads)
vkdba_folder_library(vkdba_runtime DIRS host/runtime DEPS vkdba_common vkdba_shaders Vulkan::Vulkan)
vkdba_folder_library(vkdba_kernels DIRS kernels DEPS vkdba_runtime Eigen3::Eigen)
vkdba_folder_library(vkdba_data DIRS host/data DEPS vkdba_common Eigen3::Eigen ${OpenCV_LIBS}
                     INCLUDES ${OpenCV_INCLUDE_DIRS})
# The shipped split lists (splits/) of the tree a build came from, for a binary run elsewhere.
set_source_files_properties(${CMAKE_SOURCE_DIR}/host/data/source.cpp PROPERTIES
                            COMPILE_DEFINITIONS VKDBA_SOURCE_SPLITS="${CMAKE_SOURCE_DIR}/splits")
install(DIRECTORY ${CMAKE_SOURCE_DIR}/splits DESTINATION share/vkdba)
vkdba_folder_library(vkdba_eval DIRS host/eval DEPS vkdba_common vkdba_data Eigen3::Eigen ${OpenCV_LIBS})
vkdba_folder_library(vkdba_model DIRS host/graph host/model host/train DEPS vkdba_kernels vkdba_data vkdba_eval)
# Data-parallel training over MPI (host/train/distributed.h): on where an MPI is installed.
find_package(MPI COMPONENTS CXX)
option(VKDBA_MPI "data-parallel training over MPI (mpirun -np N vkdba train)" ${MPI_CXX_FOUND})
if(VKDBA_MPI)
  if(NOT MPI_CXX_FOUND)
    message(FATAL_ERROR "VKDBA_MPI is ON but no MPI was found: apt-get install libopenmpi-dev openmpi-bin")
  endif()
  target_link_libraries(vkdba_model PUBLIC MPI::MPI_CXX)
  # Only the C API is used: the deprecated C++ bindings stay out of every translation unit.
  target_compile_definitions(vkdba_model PUBLIC VKDBA_HAVE_MPI OMPI_SKIP_MPICXX MPICH_SKIP_MPICXX)
endif()
message(STATUS "vkdba: MPI data parallelism ${VKDBA_MPI}")
# The command line's option table and its checks (CLI11 parses; the model knows no flag names).
vkdba_folder_library(vkdba_cli DIRS host/cli DEPS vkdba_model)
# vkdba export runs the source tree's tools/export_*.py (VKDBA_TOOLS overrides the folder).
set_source_files_properties(${CMAKE_SOURCE_DIR}/host/cli/export_command.cpp PROPERTIES
                            COMPILE_DEFINITIONS VKDBA_TOOLS_DIR="${CMAKE_SOURCE_DIR}/tools")

add_library(vkdba_all INTERFACE)
target_link_libraries(vkdba_all INTERFACE vkdba_cli vkdba_model vkdba_kernels vkdba_runtime vkdba_data vkdba_eval vkdba_common)

# Only the shared libraries a program uses (OpenCV's modules pull in hundreds of others): the
# programs that read no images then run on a machine without OpenCV (tools/gpu_check.sh).
add_link_options(-Wl,--as-needed)

# tools/<name>.cpp -> executable <name>
file(GLOB TOOL_SRCS CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/tools/*.cpp)
foreach(src ${TOOL_SRCS})
  get_filename_component(n ${src} NAME_WE)
  add_executable(${n} ${src})
  target_compile_options(${n} PRIVATE ${VKDBA_WARNINGS})
  target_link_libraries(${n} PRIVATE vkdba_all)
endforeach()

# tests/test_<name>.cpp -> one GoogleTest executable each, registered with ctest. GPU tests run
# twice: the second time with a 128-bit native vector width (subgroup size 4 on lavapipe) so no
# shader can assume one subgroup size. A file that says "// vkdba-test: cpu-only" runs once.
enable_testing()
file(GLOB TEST_SUPPORT CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/tests/support/*.cpp)
add_library(vkdba_testing STATIC ${TEST_SUPPORT})
target_link_libraries(vkdba_testing PUBLIC vkdba_all GTest::gtest)
target_compile_options(vkdba_testing PRIVATE ${VKDBA_WARNINGS})
file(GLOB TEST_SRCS CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/tests/test_*.cpp)
foreach(src ${TEST_SRCS})
  get_filename_component(n ${src} NAME_WE)
  add_executable(${n} ${src})
  target_compile_options(${n} PRIVATE ${VKDBA_WARNINGS})
  target_link_libraries(${n} PRIVATE vkdba_testing GTest::gtest_main)
  add_test(NAME ${n} COMMAND ${n})
  set_tests_properties(${n} PROPERTIES ENVIRONMENT "VKDBA_TEST_DATA=${CMAKE_SOURCE_DIR}/tests/data")
  file(STRINGS ${src} cpuonly REGEX "^// vkdba-test: cpu-only")
  if(NOT cpuonly)
    add_test(NAME ${n}_sg4 COMMAND ${n})
    set_tests_properties(${n}_sg4 PROPERTIES
      ENVIRONMENT "VKDBA_TEST_DATA=${CMAKE_SOURCE_DIR}/tests/data;LP_NATIVE_VECTOR_WIDTH=128")
  endif()
endforeach()

# The discrete-GPU memory path (device-local tensors, staging copies), exercised on any device.
foreach(t test_runtime test_basic)
  if(TARGET ${t})
    add_test(NAME ${t}_staging COMMAND ${t})
    set_tests_properties(${t}_staging PROPERTIES ENVIRONMENT "VKDBA_FORCE_STAGING=1")
  endif()
endforeach()

# Data parallel: two ranks on lavapipe, one thread each. mpirun refuses root unless told (CI may
# run as root), and two ranks on fewer cores need --oversubscribe.
if(VKDBA_MPI)
  add_executable(test_mpi_train ${CMAKE_SOURCE_DIR}/tests/mpi/test_mpi_train.cpp)
  target_compile_options(test_mpi_train PRIVATE ${VKDBA_WARNINGS})
  target_link_libraries(test_mpi_train PRIVATE vkdba_testing GTest::gtest)
  add_test(NAME test_mpi_train
           COMMAND ${MPIEXEC_EXECUTABLE} --oversubscribe ${MPIEXEC_NUMPROC_FLAG} 2 $<TARGET_FILE:test_mpi_train>)
  set_tests_properties(test_mpi_train PROPERTIES TIMEOUT 600 ENVIRONMENT
    "VKDBA_TEST_DATA=${CMAKE_SOURCE_DIR}/tests/data;LP_NUM_THREADS=1;OMPI_ALLOW_RUN_AS_ROOT=1;OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1")
  # The device-local memory path (each bucket through a staging copy), on lavapipe.
  add_test(NAME test_mpi_train_staging
           COMMAND ${MPIEXEC_EXECUTABLE} --oversubscribe ${MPIEXEC_NUMPROC_FLAG} 2 $<TARGET_FILE:test_mpi_train>)
  set_tests_properties(test_mpi_train_staging PROPERTIES TIMEOUT 600 ENVIRONMENT
    "VKDBA_TEST_DATA=${CMAKE_SOURCE_DIR}/tests/data;LP_NUM_THREADS=1;OMPI_ALLOW_RUN_AS_ROOT=1;OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1;VKDBA_FORCE_STAGING=1")
  # A rank that fails ends the job naming itself; the last checkpoint stays.
  add_test(NAME mpi_rank_failure
           COMMAND bash ${CMAKE_SOURCE_DIR}/tests/mpi/rank_failure.sh ${MPIEXEC_EXECUTABLE} $<TARGET_FILE:test_mpi_train>)
  set_tests_properties(mpi_rank_failure PROPERTIES TIMEOUT 600 ENVIRONMENT
    "VKDBA_TEST_DATA=${CMAKE_SOURCE_DIR}/tests/data;LP_NUM_THREADS=1;OMPI_ALLOW_RUN_AS_ROOT=1;OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1")
endif()
# The GPU variants (shared-memory tiled convolution) forced on any device, through every conv
# shape family and the whole model's gradient checks against PyTorch and finite differences.
foreach(t test_conv2d test_model)
  if(TARGET ${t})
    add_test(NAME ${t}_gpu_kernels COMMAND ${t})
    set_tests_properties(${t}_gpu_kernels PROPERTIES
      ENVIRONMENT "VKDBA_TEST_DATA=${CMAKE_SOURCE_DIR}/tests/data;VKDBA_KERNELS=gpu")
  endif()
endforeach()

# A shader with an error must fail with glslang's "file:line" message (what the build prints).
add_test(NAME shader_error_names_file_and_line
         COMMAND ${GLSLANG} --target-env vulkan1.2 -o ${CMAKE_BINARY_DIR}/broken.spv
                 ${CMAKE_SOURCE_DIR}/tests/data/broken_shader.comp)
set_tests_properties(shader_error_names_file_and_line PROPERTIES
                     PASS_REGULAR_EXPRESSION "broken_shader.comp:5: 'undeclared_variable'")

# The command line: a run folder's saved options make eval need only --run.
add_test(NAME cli_run_options COMMAND bash ${CMAKE_SOURCE_DIR}/tests/cli_run_options.sh $<TARGET_FILE:vkdba>)
# Every command checks its values, folders and inputs before it acts.
add_test(NAME cli_checks COMMAND bash ${CMAKE_SOURCE_DIR}/tests/cli_checks.sh $<TARGET_FILE:vkdba>
         $<TARGET_FILE:vkdba_ba> $<TARGET_FILE:vkdba_overfit>)
# Datasets on disk (KITTI raw with two dates, odometry, Cityscapes; read-only) through the main command.
add_test(NAME datasets_cli COMMAND bash ${CMAKE_SOURCE_DIR}/tests/datasets_cli.sh $<TARGET_FILE:vkdba>
         $<TARGET_FILE:vkdba_generate>)

# The weight tools (tools/*.py: ResNet-18 conversion, Monodepth2 import and export, ONNX) against
# PyTorch and vkdba's own inference. Debian's interpreter, which python3-torch, -torchvision and
# -onnx belong to, even when another python3 comes first on PATH.
find_program(VKDBA_DEBIAN_PYTHON3 python3 PATHS /usr/bin NO_DEFAULT_PATH)
add_test(NAME pretrained_tools
         COMMAND ${VKDBA_DEBIAN_PYTHON3} ${CMAKE_SOURCE_DIR}/tests/test_pretrained_tools.py $<TARGET_FILE:vkdba>)
# vkdba's training with BA off against its PyTorch peer on the same weights and batches.
add_test(NAME peer_train
         COMMAND ${VKDBA_DEBIAN_PYTHON3} ${CMAKE_SOURCE_DIR}/tests/test_peer_train.py $<TARGET_FILE:vkdba>)
# The share of a generated dataset that auto-masking drops at the exact geometry.
add_test(NAME automask_share
         COMMAND ${VKDBA_DEBIAN_PYTHON3} ${CMAKE_SOURCE_DIR}/tests/test_automask_share.py $<TARGET_FILE:vkdba_generate>)
# The depth network trained on the generated exact depth (the supervised ceiling), as a vkdba run.
add_test(NAME supervised_depth
         COMMAND ${VKDBA_DEBIAN_PYTHON3} ${CMAKE_SOURCE_DIR}/tests/test_supervised_depth.py $<TARGET_FILE:vkdba>)
