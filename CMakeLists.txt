cmake_minimum_required(VERSION 3.28)
project(lagrain VERSION 0.1.0 LANGUAGES CXX)  # `lagrain --version`

# C++20 named modules: clang 19 + clang-scan-deps + Ninja (see docs/design.md, "Building by hand").
set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_CXX_SCAN_FOR_MODULES ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

option(LAGRAIN_SANITIZE "Build with ASan and UBSan" OFF)
# -O1 over the build type's level (ASan's own advice): Debug's -O0 spent most of the sanitizer
# suite in unoptimised Eigen and dense test checks, and checks nothing more; asserts stay on.
set(LAGRAIN_SANITIZE_OPT "-O1" CACHE STRING "Optimisation of the sanitizer build, after the build type's flags")
if(LAGRAIN_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined
                      ${LAGRAIN_SANITIZE_OPT})
  add_link_options(-fsanitize=address,undefined)
endif()

# Fuzzing needs every object instrumented for coverage and sanitized, so it gets a build dir of its
# own (tools/fuzz): there lagrain_core is built for the fuzz targets alone.
option(LAGRAIN_FUZZ "Build the libFuzzer targets fuzz_scene and fuzz_checkpoint, with ASan and UBSan on everything" OFF)
if(LAGRAIN_FUZZ)
  add_compile_options(-fsanitize=fuzzer-no-link,address,undefined -fno-omit-frame-pointer
                      -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
endif()

find_package(PkgConfig REQUIRED)
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(OpenMP REQUIRED COMPONENTS CXX)
find_package(fmt REQUIRED)
find_package(PNG REQUIRED)
find_package(tomlplusplus REQUIRED)
find_package(CLI11 REQUIRED)
find_package(Catch2 REQUIRED)
# Least squares of `lagrain fit` (Debian libceres-dev); included only by modules/app/fit.cpp.
find_package(Ceres REQUIRED)
pkg_check_modules(osmesa REQUIRED IMPORTED_TARGET osmesa)
pkg_check_modules(cairo REQUIRED IMPORTED_TARGET cairo cairo-svg cairo-pdf cairo-ft freetype2)
# SuiteSparse 5 ships no CMake config.
find_path(CHOLMOD_INCLUDE_DIR cholmod.h PATH_SUFFIXES suitesparse REQUIRED)
find_library(CHOLMOD_LIBRARY cholmod REQUIRED)
find_library(SUITESPARSECONFIG_LIBRARY suitesparseconfig REQUIRED)
# The distributed factorisation (issue 15): MUMPS (Debian libmumps-dev, its MPI build) over Open MPI.
# ON when both are found; OFF builds modules/linalg/no_mumps.cpp instead, which refuses "mumps".
set(MPI_CXX_SKIP_MPICXX ON)  # the C interface only: no libmpi_cxx
find_package(MPI COMPONENTS CXX)
find_path(MUMPS_INCLUDE_DIR dmumps_c.h)
find_library(MUMPS_LIBRARY dmumps)
find_library(MUMPS_COMMON_LIBRARY mumps_common)
set(LAGRAIN_MUMPS_FOUND OFF)
if(MPI_CXX_FOUND AND MUMPS_INCLUDE_DIR AND MUMPS_LIBRARY AND MUMPS_COMMON_LIBRARY)
  set(LAGRAIN_MUMPS_FOUND ON)
endif()
# Not in the sanitizer and fuzzing builds by default: Open MPI's MPI_Init leaves allocations that
# LeakSanitizer reports from unloaded modules (no name to suppress); those builds check the refusal.
if(LAGRAIN_SANITIZE OR LAGRAIN_FUZZ)
  set(LAGRAIN_MUMPS_FOUND OFF)
endif()
option(LAGRAIN_MUMPS "The mumps factorisation over MPI ([path] factorization = \"mumps\", mpirun)" ${LAGRAIN_MUMPS_FOUND})
if(LAGRAIN_MUMPS AND NOT LAGRAIN_MUMPS_FOUND)
  message(FATAL_ERROR "LAGRAIN_MUMPS=ON but MPI or MUMPS was not found (Debian: libmumps-dev libopenmpi-dev)")
endif()

# The data flow, one module each: scene -> geometry -> energies -> (linalg) -> assembly
# -> continuation -> output / render; below them io (files) and the options of the algorithms,
# which the scene fills.
add_library(lagrain_core STATIC)
target_sources(lagrain_core PUBLIC FILE_SET CXX_MODULES BASE_DIRS modules FILES
  modules/io/io.cppm
  modules/options/options.cppm
  modules/continuation/options.cppm
  modules/render/options.cppm
  modules/scene/scene.cppm
  modules/scene/reader.cppm
  modules/geometry/geometry.cppm
  modules/packing/packing.cppm
  modules/energies/energies.cppm
  modules/energies/contact.cppm
  modules/linalg/krylov.cppm
  modules/linalg/linalg.cppm
  modules/linalg/mumps.cppm
  modules/linalg/tree.cppm
  modules/assembly/assembly.cppm
  modules/continuation/types.cppm
  modules/continuation/tracer.cppm
  modules/continuation/continuation.cppm
  modules/output/output.cppm
  modules/render/render.cppm
  modules/render/canvas.cppm
  modules/render/text.cppm
  modules/render/gl_api.cppm
  modules/render/gl.cppm
  modules/render/files.cppm
  modules/app/app.cppm
)
# Module implementation units (module lagrain.X;) beside their interfaces.
file(GLOB LAGRAIN_IMPL CONFIGURE_DEPENDS modules/*/*.cpp)
# One of the two definitions of the MUMPS backend: the real one, or the one that refuses it.
if(LAGRAIN_MUMPS)
  list(REMOVE_ITEM LAGRAIN_IMPL ${CMAKE_SOURCE_DIR}/modules/linalg/no_mumps.cpp)
else()
  list(REMOVE_ITEM LAGRAIN_IMPL ${CMAKE_SOURCE_DIR}/modules/linalg/mumps.cpp ${CMAKE_SOURCE_DIR}/modules/linalg/mpi.cpp)
endif()
target_sources(lagrain_core PRIVATE ${LAGRAIN_IMPL})
target_include_directories(lagrain_core PRIVATE ${CHOLMOD_INCLUDE_DIR})
# OSMesa's headers only: the renderer dlopens libOSMesa at its first frame (render/gl_api.cppm), so a
# run without frames never loads it nor the LLVM it pulls in.
target_include_directories(lagrain_core PRIVATE ${osmesa_INCLUDE_DIRS})
target_compile_options(lagrain_core PRIVATE ${osmesa_CFLAGS_OTHER})
if(LAGRAIN_MUMPS)
  # MPI's C interface only (FindMPI's CXX target would link the deprecated C++ bindings too).
  target_include_directories(lagrain_core PRIVATE ${MUMPS_INCLUDE_DIR} ${MPI_CXX_HEADER_DIR} ${MPI_CXX_COMPILER_INCLUDE_DIRS})
  # Not linked: dlopened at the first MPI start or MUMPS solver (linalg/mpi.cpp), so a run without
  # them never loads MPI, MUMPS, ScaLAPACK and gfortran (13 of 61 libraries at start-up).
  target_compile_definitions(lagrain_core PRIVATE LAGRAIN_MPI_LIBRARY="${MPI_mpi_LIBRARY}"
                             LAGRAIN_MUMPS_LIBRARY="${MUMPS_LIBRARY}")
endif()
target_link_libraries(lagrain_core PUBLIC
  Eigen3::Eigen OpenMP::OpenMP_CXX fmt::fmt PNG::PNG tomlplusplus::tomlplusplus PkgConfig::cairo ${CMAKE_DL_LIBS}
  ${CHOLMOD_LIBRARY} ${SUITESPARSECONFIG_LIBRARY} Ceres::ceres)
target_compile_options(lagrain_core PRIVATE -Wall -Wextra)

add_executable(lagrain tools/lagrain.cpp)
target_link_libraries(lagrain PRIVATE lagrain_core CLI11::CLI11)
# version.h: the project's VERSION and the checkout's commit, written at every build (cmake/version.cmake).
add_custom_target(lagrain_version
  COMMAND ${CMAKE_COMMAND} -DSOURCE=${CMAKE_SOURCE_DIR} -DOUT=${CMAKE_BINARY_DIR}/generated/version.h
          -DVERSION=${PROJECT_VERSION} -P ${CMAKE_SOURCE_DIR}/cmake/version.cmake
  BYPRODUCTS ${CMAKE_BINARY_DIR}/generated/version.h
  COMMENT "" VERBATIM)
add_dependencies(lagrain lagrain_version)
target_include_directories(lagrain PRIVATE ${CMAKE_BINARY_DIR}/generated)
# `cmake --install build --prefix DIR`: DIR/bin/lagrain, which reads nothing from the source tree (its
# font and libraries are the system's); the work-precision peers' scripts beside it, in share/.
install(TARGETS lagrain RUNTIME DESTINATION bin)
install(FILES bench/peers/scipy_newton.py bench/peers/yade_relax.py DESTINATION share/lagrain/peers)

enable_testing()
include(Catch)
file(GLOB LAGRAIN_TESTS CONFIGURE_DEPENDS tests/test_*.cpp)
add_executable(lagrain_tests tests/main.cpp ${LAGRAIN_TESTS})
target_sources(lagrain_tests PRIVATE FILE_SET CXX_MODULES BASE_DIRS tests FILES tests/support.cppm)
target_link_libraries(lagrain_tests PRIVATE lagrain_core Catch2::Catch2)
target_include_directories(lagrain_tests PRIVATE ${CHOLMOD_INCLUDE_DIR})  # test_pages: SuiteSparse_config
target_compile_definitions(lagrain_tests PRIVATE LAGRAIN_SOURCE_DIR="${CMAKE_SOURCE_DIR}"
  LAGRAIN_BINARY="$<TARGET_FILE:lagrain>" LAGRAIN_CMAKE="${CMAKE_COMMAND}" LAGRAIN_BUILD_DIR="${CMAKE_BINARY_DIR}"
  LAGRAIN_PROJECT_VERSION="${PROJECT_VERSION}")
add_dependencies(lagrain_tests lagrain)
catch_discover_tests(lagrain_tests WORKING_DIRECTORY ${CMAKE_BINARY_DIR})
# The hidden [.mpi] tests run lagrain under mpirun -n 2 (issue 15): one CTest test, not discovered.
if(LAGRAIN_MUMPS)
  target_compile_definitions(lagrain_tests PRIVATE LAGRAIN_MPIEXEC="${MPIEXEC_EXECUTABLE}")
  add_test(NAME mpi_paths COMMAND lagrain_tests "[.mpi]" WORKING_DIRECTORY ${CMAKE_BINARY_DIR})
endif()

if(LAGRAIN_FUZZ)
  foreach(target fuzz_scene fuzz_checkpoint)
    add_executable(${target} tests/fuzz/${target}.cpp)
    target_link_libraries(${target} PRIVATE lagrain_core)
    target_link_options(${target} PRIVATE -fsanitize=fuzzer)
  endforeach()
  set_target_properties(lagrain lagrain_tests PROPERTIES EXCLUDE_FROM_ALL ON)
endif()
