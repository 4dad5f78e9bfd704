# Builds one generated folder (default: generated/) with runtime_c/ into
#   pdb_controller   static library: model, controller data, OSQP solver, runtime
#   pdb_shared       shared library of the same, for the ctypes binding
#   pdb_selftest     a small C test program
#   pdb_replay       host tool: recorded measurements in, torques and step times out
# Options: -DPDB_GENERATED_DIR=/path/to/generated  -DPDB_SANITIZE=ON (ASan + UBSan)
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
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
set(PDB_STRICT -Wall -Wextra -Werror -pedantic)
if(PDB_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer -g)
  add_link_options(-fsanitize=address,undefined)
endif()

set(G "${PDB_GENERATED_DIR}")
set(OSQP_INC "${G}/osqp/inc/public" "${G}/osqp/inc/private" "${G}/osqp")

# OSQP's vendored sources: its own warnings are not ours to fix (unused helpers,
# empty print macros in embedded mode, one missing initializer field).
file(GLOB OSQP_SRC "${G}/osqp/src/*.c")
add_library(pdb_osqp OBJECT ${OSQP_SRC} "${G}/osqp/pdb_workspace.c")
target_include_directories(pdb_osqp PUBLIC ${OSQP_INC})
target_compile_options(pdb_osqp PRIVATE -Wall -Wextra -Werror -Wno-unused-parameter
  -Wno-unused-function -Wno-empty-body -Wno-missing-field-initializers -Wno-parentheses)

# CasADi's code keeps parameters (iw, w, mem) that some functions do not use.
add_library(pdb_model OBJECT "${G}/pdb_model.c")
target_include_directories(pdb_model PUBLIC "${G}")
target_compile_options(pdb_model PRIVATE ${PDB_STRICT} -Wno-unused-parameter)

add_library(pdb_runtime OBJECT "${G}/pdb_data.c" runtime_c/pdb_controller.c)
target_include_directories(pdb_runtime PUBLIC "${G}" runtime_c ${OSQP_INC})
target_compile_options(pdb_runtime PRIVATE ${PDB_STRICT})

set(PDB_OBJECTS $<TARGET_OBJECTS:pdb_osqp> $<TARGET_OBJECTS:pdb_model> $<TARGET_OBJECTS:pdb_runtime>)
add_library(pdb_controller STATIC ${PDB_OBJECTS})
add_library(pdb_shared SHARED ${PDB_OBJECTS})
set_target_properties(pdb_shared PROPERTIES OUTPUT_NAME pdb)
target_link_libraries(pdb_controller PUBLIC m)
target_link_libraries(pdb_shared PUBLIC m)

add_executable(pdb_selftest runtime_c/pdb_selftest.c)
target_include_directories(pdb_selftest PRIVATE "${G}" runtime_c ${OSQP_INC})
target_compile_options(pdb_selftest PRIVATE ${PDB_STRICT})
target_link_libraries(pdb_selftest PRIVATE pdb_controller)

add_executable(pdb_replay runtime_c/pdb_replay.c)
target_include_directories(pdb_replay PRIVATE "${G}" runtime_c ${OSQP_INC})
target_compile_options(pdb_replay PRIVATE ${PDB_STRICT})
target_link_libraries(pdb_replay PRIVATE pdb_controller)

enable_testing()
add_test(NAME pdb_selftest COMMAND pdb_selftest)
