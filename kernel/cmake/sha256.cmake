# cmake -DFILE=<file> -DOUT=<file.sha256> -P sha256.cmake: writes the SHA-256 of FILE (kernel/cmake/cache.cmake).
file(SHA256 "${FILE}" h)
file(WRITE "${OUT}" "${h}\n")
