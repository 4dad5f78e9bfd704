# Builds one generated folder (default: generated/) with runtime_c/ into
#   pdb_controller   static library: model, controller data, OSQP solver, runtime
#   pdb_shared       shared library of the same, for the ctypes binding
#   pdb_selftest     a small C test program
#   pdb_replay       host tool: recorded measurements in, torques and step times out
#   pendubot_target  the real-time target: fixed-step loop, sim or udp driver, telemetry
#                    (and, with -DPDB_EXCITE_DIR=DIR, an excitation experiment's player)
#   pdb_campaign     closed loops on simulated rigs (truth plant, measurement chain, metrics)
# Options: -DPDB_GENERATED_DIR=/path/to/generated  -DPDB_SANITIZE=ON (ASan + UBSan)
#          -DPDB_EXCITE_DIR=/path/to/experiment (pendubot excite --emit-c)
cmake_minimum_required(VERSION 3.16)
project(pendubot_mpc C)

set(PDB_GENERATED_DIR "${CMAKE_CURRENT_SOURCE_DIR}/generated" CACHE PATH "generated folder to build")
option(PDB_SANITIZE "build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
if(NOT EXISTS "${PDB_GENERATED_DIR}/pdb_data.h")
  message(FATAL_ERROR "PDB_GENERATED_DIR=${PDB_GENERATED_DIR} holds no pdb_data.h: run `pendubot generate --out DIR` first")
endif()
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

set(CMAKE_C_STANDARD 99)
set(CMAKE_C_STANDARD_REQUIRED ON)
set(CMAKE_C_EXTENSIONS OFF)
option(PDB_BAREMETAL "bare-metal build (set by the cross toolchain file): library and PIL firmware" OFF)
if(NOT PDB_BAREMETAL)
  set(CMAKE_POSITION_INDEPENDENT_CODE ON)
endif()
set(PDB_STRICT -Wall -Wextra -Werror -pedantic)
if(PDB_SANITIZE)
  # float-cast-overflow is not in GCC's 'undefined' group: a double too large for a long is UB too
  add_compile_options(-fsanitize=address,undefined,float-cast-overflow -fno-sanitize-recover=all -fno-omit-frame-pointer -g)
  add_link_options(-fsanitize=address,undefined,float-cast-overflow)
endif()

set(G "${PDB_GENERATED_DIR}")
set(OSQP_INC "${G}/osqp/inc/public" "${G}/osqp/inc/private" "${G}/osqp")

# The QP backend is the one the folder was generated for: OSQP's generated
# solver (osqp/) or DAQP's vendored core (runtime_c/vendor/daqp) on the generated
# PDB_DAQP_* data. Vendored sources get their own warning flags (their warnings
# are not ours to fix: unused helpers, empty print macros in embedded mode).
file(STRINGS "${G}/pdb_data.h" PDB_RICCATI_LINE REGEX "^#define PDB_QP_BACKEND_RICCATI 1")
if(PDB_RICCATI_LINE)
  # the structured backend: our interior-point method on the generated PDB_RIC_* stage data
  set(PDB_BACKEND riccati)
  # (and CasADi's generated stage kernels, pdb_ric.c, which keep unused parameters)
  add_library(pdb_qp OBJECT runtime_c/pdb_qp_riccati.c "${G}/pdb_ric.c")
  target_include_directories(pdb_qp PUBLIC "${G}" runtime_c)
  target_compile_options(pdb_qp PRIVATE ${PDB_STRICT})
  set_source_files_properties("${G}/pdb_ric.c" PROPERTIES COMPILE_OPTIONS -Wno-unused-parameter)
  set(PDB_QP_GLUE "")
  set(QP_INC "")
elseif(EXISTS "${G}/osqp/pdb_workspace.c")
  set(PDB_BACKEND osqp)
  file(GLOB QP_SRC "${G}/osqp/src/*.c")
  add_library(pdb_qp OBJECT ${QP_SRC} "${G}/osqp/pdb_workspace.c")
  target_include_directories(pdb_qp PUBLIC ${OSQP_INC})
  target_compile_options(pdb_qp PRIVATE -Wall -Wextra -Werror -Wno-unused-parameter
    -Wno-unused-function -Wno-empty-body -Wno-missing-field-initializers -Wno-parentheses)
  set(PDB_QP_GLUE runtime_c/pdb_qp_osqp.c)
  set(QP_INC ${OSQP_INC})
else()
  set(PDB_BACKEND daqp)
  set(DAQP_DIR "${CMAKE_CURRENT_SOURCE_DIR}/runtime_c/vendor/daqp")
  add_library(pdb_qp OBJECT "${DAQP_DIR}/src/daqp.c" "${DAQP_DIR}/src/auxiliary.c"
    "${DAQP_DIR}/src/factorization.c")
  target_include_directories(pdb_qp PUBLIC "${DAQP_DIR}/include")
  # DAQP_NO_SOFT_WEIGHTS: no soft constraints here, so no per-row weights
  target_compile_definitions(pdb_qp PUBLIC DAQP_NO_SOFT_WEIGHTS)
  target_compile_options(pdb_qp PRIVATE ${PDB_STRICT})
  set(PDB_QP_GLUE runtime_c/pdb_qp_daqp.c)
  set(QP_INC "${DAQP_DIR}/include")
endif()
message(STATUS "pendubot QP backend: ${PDB_BACKEND}")

# CasADi's code keeps parameters (iw, w, mem) that some functions do not use.
add_library(pdb_model OBJECT "${G}/pdb_model.c")
target_include_directories(pdb_model PUBLIC "${G}")
target_compile_options(pdb_model PRIVATE ${PDB_STRICT} -Wno-unused-parameter)

add_library(pdb_runtime OBJECT "${G}/pdb_data.c" runtime_c/pdb_controller.c runtime_c/pdb_estimator.c runtime_c/pdb_mhe.c ${PDB_QP_GLUE})
target_include_directories(pdb_runtime PUBLIC "${G}" runtime_c ${QP_INC})
target_compile_definitions(pdb_runtime PRIVATE DAQP_NO_SOFT_WEIGHTS)
target_compile_options(pdb_runtime PRIVATE ${PDB_STRICT})

set(PDB_OBJECTS $<TARGET_OBJECTS:pdb_qp> $<TARGET_OBJECTS:pdb_model> $<TARGET_OBJECTS:pdb_runtime>)
add_library(pdb_controller STATIC ${PDB_OBJECTS})
set_target_properties(pdb_controller PROPERTIES OUTPUT_NAME pdb)   # libpdb.a

# controller.kind "nmpc": the NMPC (runtime_c/pdb_nmpc.c and its Riccati IPM) on the generated
# pdb_nmpc_* files, a library of its own, libpdb_nmpc.a; its QP's names (pdb_ocp_qp_*) are not
# the linear MPC's (pdb_qp_*), so it links beside libpdb.a (the estimator, the swing-up)
if(EXISTS "${G}/pdb_nmpc_data.h")
  add_library(pdb_nmpc_obj OBJECT runtime_c/pdb_nmpc.c runtime_c/pdb_riccati.c
              "${G}/pdb_nmpc_data.c" "${G}/pdb_nmpc_model.c")
  target_include_directories(pdb_nmpc_obj PUBLIC "${G}" runtime_c)
  target_compile_options(pdb_nmpc_obj PRIVATE ${PDB_STRICT})
  set_source_files_properties("${G}/pdb_nmpc_model.c" PROPERTIES COMPILE_OPTIONS -Wno-unused-parameter)
  add_library(pdb_nmpc STATIC $<TARGET_OBJECTS:pdb_nmpc_obj>)
  target_link_libraries(pdb_nmpc PUBLIC m)
  set(PDB_HAVE_NMPC ON)
endif()
# and the route supervisor (runtime_c/pdb_route.c on the generated pdb_route_data.*): the
# estimator, the linear MPC and the NMPC from the angles, libpdb_route.a (linked with libpdb.a
# and libpdb_nmpc.a; libpdb_route.so holds all three, for the ctypes binding)
if(PDB_HAVE_NMPC AND EXISTS "${G}/pdb_route_data.h")
  add_library(pdb_route_obj OBJECT runtime_c/pdb_route.c runtime_c/pdb_route_est.c "${G}/pdb_route_data.c")
  target_include_directories(pdb_route_obj PUBLIC "${G}" runtime_c ${QP_INC})
  target_compile_options(pdb_route_obj PRIVATE ${PDB_STRICT})
  add_library(pdb_route STATIC $<TARGET_OBJECTS:pdb_route_obj>)
  target_link_libraries(pdb_route PUBLIC pdb_nmpc pdb_controller m)
  set(PDB_HAVE_ROUTE ON)
endif()
if(PDB_BAREMETAL)
  # per-function stack use (.su) and the call graph with it (.ci), for the worst case
  foreach(t pdb_qp pdb_model pdb_runtime)
    target_compile_options(${t} PRIVATE -fstack-usage -fcallgraph-info=su)
  endforeach()
  if(PDB_HAVE_NMPC)
    target_compile_options(pdb_nmpc_obj PRIVATE -fstack-usage -fcallgraph-info=su)
  endif()
  if(PDB_HAVE_ROUTE)
    target_compile_options(pdb_route_obj PRIVATE -fstack-usage -fcallgraph-info=su)
  endif()
  target_link_libraries(pdb_controller PUBLIC m)
  set(PDB_PIL_STATES_DIR "" CACHE PATH "folder holding pdb_pil_states.h (written by pendubot pil)")
  # a PIL firmware: its harness, the header folder pendubot pil wrote, the library it runs
  function(pdb_pil_firmware name harness_dir lib)
    add_executable(${name} runtime_c/pil/${name}.c runtime_c/pil/pdb_startup.c)
    target_include_directories(${name} PRIVATE "${G}" runtime_c "${harness_dir}")
    target_compile_options(${name} PRIVATE ${PDB_STRICT})
    target_link_libraries(${name} PRIVATE ${lib})
    target_link_options(${name} PRIVATE "-T${CMAKE_CURRENT_SOURCE_DIR}/runtime_c/pil/mps2_an500.ld")
    set_target_properties(${name} PROPERTIES SUFFIX ".elf")
  endfunction()
  if(PDB_PIL_STATES_DIR)
    pdb_pil_firmware(pdb_pil "${PDB_PIL_STATES_DIR}" pdb_controller)
  endif()
  # the NMPC's firmware: the host's calls along a route replayed (pendubot pil, target/pil_nmpc.py)
  set(PDB_PIL_NMPC_DIR "" CACHE PATH "folder holding pdb_pil_nmpc_events.h (written by pendubot pil)")
  if(PDB_PIL_NMPC_DIR AND PDB_HAVE_NMPC)
    pdb_pil_firmware(pdb_pil_nmpc "${PDB_PIL_NMPC_DIR}" pdb_nmpc)
  endif()
  set(PDB_PIL_ROUTE_DIR "" CACHE PATH "folder holding pdb_pil_route_angles.h (written by pendubot pil)")
  if(PDB_PIL_ROUTE_DIR AND PDB_HAVE_ROUTE)
    pdb_pil_firmware(pdb_pil_route "${PDB_PIL_ROUTE_DIR}" pdb_route)
  endif()
  return()
endif()

add_library(pdb_shared SHARED ${PDB_OBJECTS})
set_target_properties(pdb_shared PROPERTIES OUTPUT_NAME pdb)
if(PDB_HAVE_ROUTE)
  # (with the host's timing harness of `pendubot bench`, not a part of the controller)
  add_library(pdb_route_shared SHARED $<TARGET_OBJECTS:pdb_route_obj> $<TARGET_OBJECTS:pdb_nmpc_obj> ${PDB_OBJECTS}
    runtime_c/pdb_route_replay.c)
  target_include_directories(pdb_route_shared PRIVATE "${G}" runtime_c ${QP_INC})
  target_compile_options(pdb_route_shared PRIVATE ${PDB_STRICT})
  set_target_properties(pdb_route_shared PROPERTIES OUTPUT_NAME pdb_route)
  target_link_libraries(pdb_route_shared PUBLIC m)
endif()
target_link_libraries(pdb_controller PUBLIC m)
target_link_libraries(pdb_shared PUBLIC m)

add_executable(pdb_selftest runtime_c/pdb_selftest.c)
target_include_directories(pdb_selftest PRIVATE "${G}" runtime_c)
target_compile_options(pdb_selftest PRIVATE ${PDB_STRICT})
target_link_libraries(pdb_selftest PRIVATE pdb_controller)

add_executable(pdb_replay runtime_c/pdb_replay.c)
target_include_directories(pdb_replay PRIVATE "${G}" runtime_c)
target_compile_options(pdb_replay PRIVATE ${PDB_STRICT})
target_link_libraries(pdb_replay PRIVATE pdb_controller)

# the simulated rigs' truth plant (pdb_plant.c): campaigns, and the target's sim driver
add_library(pdb_plant OBJECT "${G}/pdb_plant.c")
target_include_directories(pdb_plant PUBLIC "${G}")
target_compile_options(pdb_plant PRIVATE ${PDB_STRICT} -Wno-unused-parameter)

# The real-time target (Linux/POSIX): periodic loop, drivers, telemetry. With
# -DPDB_EXCITE_DIR=DIR (DIR/pdb_excite_data.c from `pendubot excite --emit-c DIR`)
# it also plays that excitation experiment (--excite 1).
set(PDB_EXCITE_DIR "" CACHE PATH "folder holding pdb_excite_data.c (pendubot excite --emit-c)")
set(PDB_TARGET_SRC runtime_c/target/pdb_target.c runtime_c/target/pdb_driver_sim.c
  runtime_c/target/pdb_driver_udp.c runtime_c/target/pdb_packet.c $<TARGET_OBJECTS:pdb_plant>)
if(PDB_EXCITE_DIR)
  if(NOT EXISTS "${PDB_EXCITE_DIR}/pdb_excite_data.c")
    message(FATAL_ERROR "PDB_EXCITE_DIR=${PDB_EXCITE_DIR} holds no pdb_excite_data.c: run `pendubot excite --emit-c DIR` first")
  endif()
  list(APPEND PDB_TARGET_SRC runtime_c/target/pdb_excite.c "${PDB_EXCITE_DIR}/pdb_excite_data.c")
endif()
add_executable(pendubot_target ${PDB_TARGET_SRC})
target_include_directories(pendubot_target PRIVATE "${G}" runtime_c runtime_c/target)
target_compile_options(pendubot_target PRIVATE ${PDB_STRICT})
if(PDB_EXCITE_DIR)
  target_compile_definitions(pendubot_target PRIVATE PDB_EXCITE)
endif()
target_link_libraries(pendubot_target PRIVATE pdb_controller)
if(PDB_HAVE_ROUTE)   # the same loop with the route supervisor in the controller's place
  add_executable(pendubot_target_route runtime_c/target/pdb_target.c runtime_c/target/pdb_driver_sim.c
    runtime_c/target/pdb_driver_udp.c runtime_c/target/pdb_packet.c $<TARGET_OBJECTS:pdb_plant>)
  target_include_directories(pendubot_target_route PRIVATE "${G}" runtime_c runtime_c/target)
  target_compile_options(pendubot_target_route PRIVATE ${PDB_STRICT})
  target_compile_definitions(pendubot_target_route PRIVATE PDB_ROUTE)
  target_link_libraries(pendubot_target_route PRIVATE pdb_route)
endif()

# campaigns: the controller on simulated rigs (the truth plant pdb_plant.c, the
# measurement chain and the run metrics), one run per input line
add_executable(pdb_campaign runtime_c/sim/pdb_campaign.c runtime_c/sim/pdb_rig.c $<TARGET_OBJECTS:pdb_plant>)
target_include_directories(pdb_campaign PRIVATE "${G}" runtime_c runtime_c/sim)
target_compile_options(pdb_campaign PRIVATE ${PDB_STRICT})
target_link_libraries(pdb_campaign PRIVATE pdb_controller)

# how long the machine takes the CPU away (context for the target's timing)
add_executable(pdb_latency runtime_c/target/pdb_latency.c)
target_compile_options(pdb_latency PRIVATE ${PDB_STRICT})

enable_testing()
add_test(NAME pdb_selftest COMMAND pdb_selftest)
