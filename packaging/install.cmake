# Runs at install time (cmake --install, and CPack for the .deb): writes the systemd units,
# the sample config, the sysusers.d entry and kimodo-export.pc with the paths of the prefix
# being installed to, so `--prefix STAGE` gives units that name STAGE/bin/kimodo-exportd and
# the package (prefix /usr) gives /usr/bin and /etc. KX_* come from install(CODE) in the top
# CMakeLists.txt.
set(prefix "${CMAKE_INSTALL_PREFIX}")
string(REGEX REPLACE "(.)/+$" "\\1" prefix "${prefix}")
# GNUInstallDirs' rule for SYSCONFDIR: /etc for the /usr and / prefixes
if(prefix STREQUAL "/usr" OR prefix STREQUAL "/")
  set(KX_SYSCONFDIR /etc)
else()
  set(KX_SYSCONFDIR "${prefix}/etc")
endif()
if(prefix STREQUAL "/")
  set(prefix "")
endif()
set(KX_FULL_BINDIR "${prefix}/${KX_BINDIR}")
# one folder per destination, so two installs at once (tests, cpack) never share a file
string(MD5 dest "$ENV{DESTDIR}|${prefix}")
set(gen "${KX_BINARY_DIR}/packaging/${dest}")

configure_file("${KX_SOURCE_DIR}/systemd/kimodo-exportd.service.in"
               "${gen}/kimodo-exportd.service" @ONLY)
configure_file("${KX_SOURCE_DIR}/packaging/kimodo-export.pc.in" "${gen}/kimodo-export.pc" @ONLY)

file(INSTALL DESTINATION "${prefix}/lib/systemd/system" TYPE FILE FILES
     "${gen}/kimodo-exportd.service" "${KX_SOURCE_DIR}/systemd/kimodo-exportd.socket")
file(INSTALL DESTINATION "${prefix}/lib/sysusers.d" TYPE FILE
     RENAME kimodo-exportd.conf FILES "${KX_SOURCE_DIR}/systemd/kimodo-exportd.sysusers")
file(INSTALL DESTINATION "${prefix}/${KX_LIBDIR}/pkgconfig" TYPE FILE
     FILES "${gen}/kimodo-export.pc")

# An operator's edited config is never overwritten; the sample always lands in share/.
file(INSTALL DESTINATION "${prefix}/share/kimodo-exportd" TYPE FILE
     FILES "${KX_SOURCE_DIR}/systemd/kimodo-exportd.conf")
if(EXISTS "$ENV{DESTDIR}${KX_SYSCONFDIR}/kimodo-exportd.conf")
  message(STATUS "Keeping: $ENV{DESTDIR}${KX_SYSCONFDIR}/kimodo-exportd.conf (the sample is "
                 "${prefix}/share/kimodo-exportd/kimodo-exportd.conf)")
else()
  file(INSTALL DESTINATION "${KX_SYSCONFDIR}" TYPE FILE
       FILES "${KX_SOURCE_DIR}/systemd/kimodo-exportd.conf")
endif()
