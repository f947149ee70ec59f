# Builds the plant FMUs from C: FMI 2.0 (Co-Simulation + Model Exchange) as
# <Model>.fmu, and FMI 3.0 (Co-Simulation) as <Model>3.fmu, both from the same
# <Model>/model.c on the shared glue.
#
#   cmake -S fmu -B build && cmake --build build    ->  build/fmus/<Model>.fmu, <Model>3.fmu
#
# `pip install .` runs this same file through scikit-build-core and installs the
# FMUs into the Python package (cosim/fmi/fmus), and the C sources that
# `cosim export-controller` compiles into cosim/fmi/fmu_sources.
cmake_minimum_required(VERSION 3.18)
project(linkage_cosim_fmus C)

set(FMI2_INCLUDE_DIR "" CACHE PATH "Folder holding fmi2Functions.h and fmi3Functions.h (default: the installed fmpy's c-code folder)")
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
if(NOT EXISTS "${FMI2_INCLUDE_DIR}/fmi3Functions.h")
  message(FATAL_ERROR
    "FMI 3.0 headers (fmi3Functions.h) not found beside the FMI 2.0 ones in '${FMI2_INCLUDE_DIR}'. "
    "fmpy >= 0.3 ships both; or pass -DFMI2_INCLUDE_DIR=<folder with both>.")
endif()
message(STATUS "FMI 2.0 and 3.0 headers: ${FMI2_INCLUDE_DIR}")

if(SKBUILD)
  set(FMU_INSTALL_DIR "cosim/fmi/fmus")
else()
  set(FMU_INSTALL_DIR "share/linkage-cosim/fmus" CACHE STRING "Where `cmake --install` puts the FMUs")
endif()

# FMI 2.0 platform folder name, e.g. linux64; FMI 3.0 platform tuple, e.g. x86_64-linux
if(CMAKE_SYSTEM_NAME STREQUAL "Windows")
  set(FMI_OS win)
  set(FMI3_OS windows)
elseif(CMAKE_SYSTEM_NAME STREQUAL "Darwin")
  set(FMI_OS darwin)
  set(FMI3_OS darwin)
else()
  set(FMI_OS linux)
  set(FMI3_OS linux)
endif()
math(EXPR FMI_BITS "${CMAKE_SIZEOF_VOID_P} * 8")
string(TOLOWER "${CMAKE_SYSTEM_PROCESSOR}" FMI3_ARCH)
if(FMI3_ARCH MATCHES "^(amd64|x64)$")
  set(FMI3_ARCH x86_64)
elseif(FMI3_ARCH MATCHES "^arm64$")
  set(FMI3_ARCH aarch64)
endif()
set(FMI2_PLATFORM "${FMI_OS}${FMI_BITS}")
set(FMI3_PLATFORM "${FMI3_ARCH}-${FMI3_OS}")

set(GLUE "${CMAKE_CURRENT_SOURCE_DIR}/glue")
set(FMU_OUTPUT_DIR "${CMAKE_BINARY_DIR}/fmus")
# The glue every plant FMU is built from, besides the FMI version's own file.
set(SHARED_GLUE_SOURCES instance.c rk4.c)
set(SHARED_GLUE_HEADERS model.h instance.h rk4.h)

# One FMU of MODEL for FMI version 2 or 3. The FMI 3.0 one is named <MODEL>3
# (file and model identifier), so both builds install side by side in one folder
# and each file's name is its model identifier, as FMI 2.0 FMUs' names are.
function(add_fmu MODEL FMI_VERSION)
  set(src "${CMAKE_CURRENT_SOURCE_DIR}/${MODEL}/model.c")
  if(FMI_VERSION EQUAL 3)
    set(ID "${MODEL}3")
    set(platform "${FMI3_PLATFORM}")
  else()
    set(ID "${MODEL}")
    set(platform "${FMI2_PLATFORM}")
  endif()
  set(gen "${CMAKE_CURRENT_BINARY_DIR}/${ID}")
  set(stage "${gen}/stage")
  set(glue_sources fmi${FMI_VERSION}_glue.c ${SHARED_GLUE_SOURCES})
  list(TRANSFORM glue_sources PREPEND "${GLUE}/" OUTPUT_VARIABLE glue_paths)
  list(TRANSFORM SHARED_GLUE_HEADERS PREPEND "${GLUE}/" OUTPUT_VARIABLE header_paths)

  # The GUID changes whenever the variable table or the XML generator changes.
  set(MODEL "${ID}") # config.h.in's @MODEL@: the model identifier
  file(READ "${src}" model_text)
  file(READ "${GLUE}/md_gen.c" generator_text)
  string(MD5 h "${ID}${model_text}${generator_text}")
  string(REGEX REPLACE "^(........)(....)(....)(....)(............)$" "{\\1-\\2-\\3-\\4-\\5}" MODEL_GUID "${h}")
  configure_file("${CMAKE_CURRENT_SOURCE_DIR}/config.h.in" "${gen}/config.h" @ONLY)
  set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS "${src}" "${GLUE}/md_gen.c")

  add_library(${ID} SHARED ${glue_paths} "${src}")
  add_executable(${ID}_md "${GLUE}/md_gen.c" ${glue_paths} "${src}")
  target_compile_definitions(${ID}_md PRIVATE FMI_VERSION=${FMI_VERSION})
  foreach(target ${ID} ${ID}_md)
    target_include_directories(${target} PRIVATE "${GLUE}" "${FMI2_INCLUDE_DIR}" "${gen}")
    target_compile_options(${target} PRIVATE -O2 -Wall -Wextra)
    if(NOT WIN32)
      target_link_libraries(${target} PRIVATE m)
    endif()
  endforeach()
  set_target_properties(${ID} PROPERTIES PREFIX "" C_VISIBILITY_PRESET hidden
    LIBRARY_OUTPUT_DIRECTORY "${stage}/binaries/${platform}"
    RUNTIME_OUTPUT_DIRECTORY "${stage}/binaries/${platform}")

  # FMI 2.0 lists the sources in the model description, FMI 3.0 in sources/buildDescription.xml
  if(FMI_VERSION EQUAL 3)
    set(md_outputs "${stage}/modelDescription.xml" "${stage}/sources/buildDescription.xml")
  else()
    set(md_outputs "${stage}/modelDescription.xml")
  endif()
  set(fmu "${FMU_OUTPUT_DIR}/${ID}.fmu")
  add_custom_command(OUTPUT "${fmu}"
    COMMAND "${CMAKE_COMMAND}" -E rm -rf "${stage}/sources"
    COMMAND "${CMAKE_COMMAND}" -E make_directory "${stage}/sources" "${FMU_OUTPUT_DIR}"
    COMMAND "${CMAKE_COMMAND}" -E copy ${glue_paths} ${header_paths} "${src}" "${gen}/config.h" "${stage}/sources/"
    COMMAND $<TARGET_FILE:${ID}_md> ${md_outputs} ${glue_sources} model.c
    COMMAND "${CMAKE_COMMAND}" -E rm -f "${fmu}"
    COMMAND "${CMAKE_COMMAND}" -E chdir "${stage}" "${CMAKE_COMMAND}" -E tar cf "${fmu}" --format=zip modelDescription.xml binaries sources
    DEPENDS ${ID} ${ID}_md ${header_paths}
    COMMENT "Packing ${ID}.fmu")
  add_custom_target(${ID}_fmu ALL DEPENDS "${fmu}")
  install(FILES "${fmu}" DESTINATION "${FMU_INSTALL_DIR}")
endfunction()

foreach(version 2 3)
  add_fmu(TwoBarLinkage ${version})
  add_fmu(TwoMass ${version})
endforeach()

# `cosim export-controller` and `cosim export-ssp` compile FMUs at export time from
# the glue and the templates, so the package carries their sources.
if(SKBUILD)
  set(SOURCE_INSTALL_DIR "cosim/fmi/fmu_sources")
else()
  set(SOURCE_INSTALL_DIR "share/linkage-cosim/fmu_sources" CACHE STRING
      "Where `cmake --install` puts the C sources of the controller export")
endif()
install(FILES "${GLUE}/fmi2_glue.c" "${GLUE}/fmi3_glue.c" "${GLUE}/instance.c" "${GLUE}/instance.h" "${GLUE}/md_gen.c"
              "${GLUE}/model.h" "${GLUE}/rotation.h"
        DESTINATION "${SOURCE_INSTALL_DIR}/glue")
# the templates compiled at export time: the controller, and the signal and
# rotation FMUs of `cosim export-ssp`
foreach(template LqgController Signal Rotation)
  install(FILES "${CMAKE_CURRENT_SOURCE_DIR}/${template}/model.c"
          DESTINATION "${SOURCE_INSTALL_DIR}/${template}")
endforeach()
install(FILES "${CMAKE_CURRENT_SOURCE_DIR}/config.h.in" DESTINATION "${SOURCE_INSTALL_DIR}")

# The C stepping loop of the co-simulation master (cosim/master/native.py)
add_subdirectory("${CMAKE_CURRENT_SOURCE_DIR}/../cosim/master/native" "${CMAKE_BINARY_DIR}/native")
# The chunk scanner of the trace reader (traces/_scan.py)
add_subdirectory("${CMAKE_CURRENT_SOURCE_DIR}/../traces/native" "${CMAKE_BINARY_DIR}/traces_native")
