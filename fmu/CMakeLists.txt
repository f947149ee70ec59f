# Builds the plant FMUs (FMI 2.0, Co-Simulation + Model Exchange) from C.
#
#   cmake -S fmu -B build && cmake --build build    ->  build/fmus/<Model>.fmu
#
# `pip install .` runs this same file through scikit-build-core and installs the
# FMUs into the Python package (cosim/fmus), and the C sources that
# `cosim export-controller` compiles into controllers/fmu_sources.
cmake_minimum_required(VERSION 3.18)
project(linkage_cosim_fmus C)

set(FMI2_INCLUDE_DIR "" CACHE PATH "Folder holding fmi2Functions.h (default: the installed fmpy's c-code folder)")
if(NOT FMI2_INCLUDE_DIR)
  find_package(Python3 COMPONENTS Interpreter QUIET)
  if(Python3_Interpreter_FOUND)
    execute_process(
      COMMAND "${Python3_EXECUTABLE}" -c "import fmpy, os; print(os.path.join(os.path.dirname(fmpy.__file__), 'c-code'), end='')"
      OUTPUT_VARIABLE FMI2_INCLUDE_DIR ERROR_QUIET)
  endif()
endif()
if(NOT EXISTS "${FMI2_INCLUDE_DIR}/fmi2Functions.h")
  message(FATAL_ERROR
    "FMI 2.0 headers not found (looked in '${FMI2_INCLUDE_DIR}'). Either `pip install fmpy` "
    "for the Python found by CMake, or pass -DFMI2_INCLUDE_DIR=<folder with fmi2Functions.h>.")
endif()
message(STATUS "FMI 2.0 headers: ${FMI2_INCLUDE_DIR}")

if(SKBUILD)
  set(FMU_INSTALL_DIR "cosim/fmus")
else()
  set(FMU_INSTALL_DIR "share/linkage-cosim/fmus" CACHE STRING "Where `cmake --install` puts the FMUs")
endif()

# FMI platform folder name, e.g. linux64
if(CMAKE_SYSTEM_NAME STREQUAL "Windows")
  set(FMI_OS win)
elseif(CMAKE_SYSTEM_NAME STREQUAL "Darwin")
  set(FMI_OS darwin)
else()
  set(FMI_OS linux)
endif()
math(EXPR FMI_BITS "${CMAKE_SIZEOF_VOID_P} * 8")
set(FMI_PLATFORM "${FMI_OS}${FMI_BITS}")

set(GLUE "${CMAKE_CURRENT_SOURCE_DIR}/glue")
set(FMU_OUTPUT_DIR "${CMAKE_BINARY_DIR}/fmus")

function(add_fmu MODEL)
  set(src "${CMAKE_CURRENT_SOURCE_DIR}/${MODEL}/model.c")
  set(gen "${CMAKE_CURRENT_BINARY_DIR}/${MODEL}")
  set(stage "${gen}/stage")

  # The GUID changes whenever the variable table or the XML generator changes.
  file(READ "${src}" model_text)
  file(READ "${GLUE}/md_gen.c" generator_text)
  string(MD5 h "${MODEL}${model_text}${generator_text}")
  string(REGEX REPLACE "^(........)(....)(....)(....)(............)$" "{\\1-\\2-\\3-\\4-\\5}" MODEL_GUID "${h}")
  configure_file("${CMAKE_CURRENT_SOURCE_DIR}/config.h.in" "${gen}/config.h" @ONLY)
  set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS "${src}" "${GLUE}/md_gen.c")

  add_library(${MODEL} SHARED "${GLUE}/fmi2_glue.c" "${src}")
  add_executable(${MODEL}_md "${GLUE}/md_gen.c" "${GLUE}/fmi2_glue.c" "${src}")
  foreach(target ${MODEL} ${MODEL}_md)
    target_include_directories(${target} PRIVATE "${GLUE}" "${FMI2_INCLUDE_DIR}" "${gen}")
    target_compile_options(${target} PRIVATE -O2 -Wall -Wextra)
    if(NOT WIN32)
      target_link_libraries(${target} PRIVATE m)
    endif()
  endforeach()
  set_target_properties(${MODEL} PROPERTIES PREFIX "" C_VISIBILITY_PRESET hidden
    LIBRARY_OUTPUT_DIRECTORY "${stage}/binaries/${FMI_PLATFORM}"
    RUNTIME_OUTPUT_DIRECTORY "${stage}/binaries/${FMI_PLATFORM}")

  set(fmu "${FMU_OUTPUT_DIR}/${MODEL}.fmu")
  add_custom_command(OUTPUT "${fmu}"
    COMMAND "${CMAKE_COMMAND}" -E make_directory "${stage}/sources" "${FMU_OUTPUT_DIR}"
    COMMAND "${CMAKE_COMMAND}" -E copy "${GLUE}/fmi2_glue.c" "${GLUE}/model.h" "${src}" "${gen}/config.h" "${stage}/sources/"
    COMMAND $<TARGET_FILE:${MODEL}_md> "${stage}/modelDescription.xml" fmi2_glue.c model.c
    COMMAND "${CMAKE_COMMAND}" -E rm -f "${fmu}"
    COMMAND "${CMAKE_COMMAND}" -E chdir "${stage}" "${CMAKE_COMMAND}" -E tar cf "${fmu}" --format=zip modelDescription.xml binaries sources
    DEPENDS ${MODEL} ${MODEL}_md "${GLUE}/model.h"
    COMMENT "Packing ${MODEL}.fmu")
  add_custom_target(${MODEL}_fmu ALL DEPENDS "${fmu}")
  install(FILES "${fmu}" DESTINATION "${FMU_INSTALL_DIR}")
endfunction()

add_fmu(TwoBarLinkage)
add_fmu(TwoMass)

# `cosim export-controller` and `cosim export-ssp` compile FMUs at export time from
# the glue and the templates, so the package carries their sources.
if(SKBUILD)
  set(SOURCE_INSTALL_DIR "controllers/fmu_sources")
else()
  set(SOURCE_INSTALL_DIR "share/linkage-cosim/fmu_sources" CACHE STRING
      "Where `cmake --install` puts the C sources of the controller export")
endif()
install(FILES "${GLUE}/fmi2_glue.c" "${GLUE}/md_gen.c" "${GLUE}/model.h" "${GLUE}/rotation.h"
        DESTINATION "${SOURCE_INSTALL_DIR}/glue")
# the templates compiled at export time: the controller, and the signal and
# rotation FMUs of `cosim export-ssp`
foreach(template LqgController Signal Rotation)
  install(FILES "${CMAKE_CURRENT_SOURCE_DIR}/${template}/model.c"
          DESTINATION "${SOURCE_INSTALL_DIR}/${template}")
endforeach()
install(FILES "${CMAKE_CURRENT_SOURCE_DIR}/config.h.in" DESTINATION "${SOURCE_INSTALL_DIR}")

# The C stepping loop of the co-simulation master (cosim/native.py)
add_subdirectory("${CMAKE_CURRENT_SOURCE_DIR}/../cosim/native" "${CMAKE_BINARY_DIR}/native")
