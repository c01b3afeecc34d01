# Rehap device firmware: the portable core, its host port and its tests.
# The Due port (ports/due) is built by arduino-cli, not here; the core's
# target build is checked by tools/firmware-check.sh.
cmake_minimum_required(VERSION 3.22)
project(rehap_device CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE RelWithDebInfo)
endif()

set(REHAP_REPO_ROOT ${CMAKE_CURRENT_SOURCE_DIR}/..)
set(REHAP_GENERATED ${CMAKE_CURRENT_BINARY_DIR}/generated)

# One source of truth for the hard envelope: the routines package's JSON.
set(ENVELOPE_JSON ${REHAP_REPO_ROOT}/routines/src/rehap_routines/envelope.json)
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${ENVELOPE_JSON})
file(READ ${ENVELOPE_JSON} envelope_text)
foreach(link femur tibia)
  foreach(field min_deg max_deg max_speed_deg_s)
    string(JSON value GET "${envelope_text}" ${link} ${field})
    set(ENVELOPE_${link}_${field} ${value})
  endforeach()
endforeach()
string(JSON ENVELOPE_default_speed_deg_s GET "${envelope_text}" default_speed_deg_s)
configure_file(core/envelope.hpp.in ${REHAP_GENERATED}/envelope.hpp @ONLY)

set(REHAP_WARNINGS -Wall -Wextra -Wpedantic -Wshadow -Wdouble-promotion -Wconversion -Wno-sign-conversion)

file(GLOB_RECURSE REHAP_CORE_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/core/*.cpp)
if(REHAP_CORE_SOURCES)
  add_library(rehap_core STATIC ${REHAP_CORE_SOURCES})
  target_include_directories(rehap_core PUBLIC core ${REHAP_GENERATED})
  target_compile_options(rehap_core PRIVATE ${REHAP_WARNINGS})
else()  # header-only so far
  add_library(rehap_core INTERFACE)
  target_include_directories(rehap_core INTERFACE core ${REHAP_GENERATED})
endif()

file(GLOB_RECURSE REHAP_HOST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/ports/host/*.cpp)
if(REHAP_HOST_SOURCES)
  add_library(rehap_host STATIC ${REHAP_HOST_SOURCES})
  target_include_directories(rehap_host PUBLIC ports/host)
  target_link_libraries(rehap_host PUBLIC rehap_core)
  target_compile_options(rehap_host PRIVATE ${REHAP_WARNINGS})
endif()

# The simulator's physics model of leg, robot and motors (host only, double).
find_package(nlohmann_json 3 REQUIRED)
file(GLOB REHAP_PLANT_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/sim/plant/*.cpp)
if(REHAP_PLANT_SOURCES)
  add_library(rehap_plant STATIC ${REHAP_PLANT_SOURCES})
  target_include_directories(rehap_plant PUBLIC sim/plant)
  target_link_libraries(rehap_plant PUBLIC rehap_core nlohmann_json::nlohmann_json)
  target_compile_options(rehap_plant PRIVATE ${REHAP_WARNINGS})
endif()

if(TARGET rehap_plant)
  add_executable(bench_plant ${REHAP_REPO_ROOT}/bench/plant/bench_plant.cpp)
  target_link_libraries(bench_plant PRIVATE rehap_plant)
endif()

include(CTest)
if(BUILD_TESTING)
  find_package(GTest REQUIRED)
  include(GoogleTest)
  file(GLOB REHAP_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/tests/*.cpp)
  add_executable(device_tests ${REHAP_TEST_SOURCES})
  target_link_libraries(device_tests PRIVATE rehap_core GTest::gtest_main nlohmann_json::nlohmann_json)
  foreach(lib rehap_host rehap_plant)
    if(TARGET ${lib})
      target_link_libraries(device_tests PRIVATE ${lib})
    endif()
  endforeach()
  target_compile_definitions(device_tests PRIVATE
    REHAP_REPO_ROOT="${REHAP_REPO_ROOT}"
    REHAP_TRAJECTORY_VECTORS="${REHAP_REPO_ROOT}/routines/vectors/trajectory.json")
  gtest_discover_tests(device_tests DISCOVERY_TIMEOUT 60)

  # The checked-in vectors are exactly what their generators write.
  find_package(Python3 REQUIRED COMPONENTS Interpreter)
  add_test(NAME vectors_protocol_current COMMAND Python3::Interpreter ${CMAKE_CURRENT_SOURCE_DIR}/vectors/make_protocol_vectors.py --check)
  add_test(NAME vectors_trajectory_current COMMAND Python3::Interpreter ${REHAP_REPO_ROOT}/routines/vectors/make_trajectory_vectors.py --check)

  # Each fuzz/*.cpp is its own executable, built with the core under
  # AddressSanitizer + UndefinedBehaviorSanitizer, and run as a test.
  file(GLOB REHAP_FUZZ_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/fuzz/*.cpp)
  foreach(fuzz_source ${REHAP_FUZZ_SOURCES})
    get_filename_component(fuzz_name ${fuzz_source} NAME_WE)
    add_executable(${fuzz_name} ${fuzz_source} ${REHAP_CORE_SOURCES})
    target_include_directories(${fuzz_name} PRIVATE core ${REHAP_GENERATED})
    set(sanitize -fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer)
    target_compile_options(${fuzz_name} PRIVATE ${sanitize})
    target_link_options(${fuzz_name} PRIVATE ${sanitize})
    target_compile_definitions(${fuzz_name} PRIVATE REHAP_REPO_ROOT="${REHAP_REPO_ROOT}")
    add_test(NAME ${fuzz_name} COMMAND ${fuzz_name})
  endforeach()
endif()

# ---- rehap-sim (device/sim/*.cpp, not plant/): the firmware core driven by the
# plant, over a pty / TCP link in real time or in lockstep batch mode. The
# library is everything but main.cpp, so the tests can run scenarios in
# process (device/tests/test_sim*.cpp). See device/sim/README.md.
file(GLOB REHAP_SIM_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/sim/*.cpp)
list(REMOVE_ITEM REHAP_SIM_SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/sim/main.cpp)
if(REHAP_SIM_SOURCES AND TARGET rehap_plant AND TARGET rehap_host)
  add_library(rehap_sim STATIC ${REHAP_SIM_SOURCES})
  target_include_directories(rehap_sim PUBLIC sim)
  target_link_libraries(rehap_sim PUBLIC rehap_core rehap_plant rehap_host nlohmann_json::nlohmann_json util)
  target_compile_options(rehap_sim PRIVATE ${REHAP_WARNINGS})
  add_executable(rehap-sim sim/main.cpp)
  target_link_libraries(rehap-sim PRIVATE rehap_sim)
  target_compile_options(rehap-sim PRIVATE ${REHAP_WARNINGS})
  if(TARGET device_tests)
    target_link_libraries(device_tests PRIVATE rehap_sim)
  endif()
endif()
# ---- end rehap-sim
