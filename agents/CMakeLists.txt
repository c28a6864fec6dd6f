# goat_agents: networks on Eigen (nn/), policies, scripted agents and checkpoints.
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
goat_add_library(goat_agents
  SOURCES
    nn/tensor.cc
    nn/module.cc
    nn/layers.cc
    nn/heads.cc
    nn/optim.cc
    nn/safetensors.cc
    nn/gemm.cc
    nn/gemm_generic.cc
    nn/gemm_avx2.cc
    nn/gemm_avx512.cc
    nn/gemm_bf16.cc
    policy.cc
    scripted.cc
    registry.cc
    eval.cc
    stats.cc
    checkpoint.cc
    reaching.cc
  DEPS goat_game Eigen3::Eigen
  PRIVATE_DEPS nlohmann_json::nlohmann_json)

# The GEMM kernels per instruction set; gemm.cc picks one at run time (never -march=native).
# GCC 12 warns about its own AVX-512 headers (an intentionally self-initialised __Y). The baseline
# build passes the kernels' 8-float vectors in pairs of SSE registers; -Wno-psabi silences GCC's note
# that this differs from the AVX calling convention (they are internal, inlined functions). With
# FMA, a·b + c is contracted to one fused multiply-add (ISO C++ mode leaves it off by default).
set_source_files_properties(nn/gemm_generic.cc PROPERTIES COMPILE_OPTIONS "-Wno-psabi")
set_source_files_properties(nn/gemm_avx2.cc PROPERTIES COMPILE_OPTIONS "-mavx2;-mfma;-ffp-contract=fast")
set_source_files_properties(nn/gemm_bf16.cc PROPERTIES COMPILE_OPTIONS
                            "-mavx512f;-mavx512bw;-mavx512vl;-mavx512dq;-mavx512bf16;-mfma;-Wno-maybe-uninitialized;-Wno-uninitialized")
set_source_files_properties(nn/gemm_avx512.cc PROPERTIES COMPILE_OPTIONS
                            "-mavx512f;-mavx512dq;-mavx2;-mfma;-ffp-contract=fast;-Wno-maybe-uninitialized;-Wno-uninitialized")
