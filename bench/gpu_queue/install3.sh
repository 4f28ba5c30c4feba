# Sourced on the device machine: the three calls each carry one of .device_lead/chunks/part_{0,1,2}
# (warp's tar.zst then numba's, byte-split); the third unpacks both into /root/site.
mkdir -p /root/.parts; cp .device_lead/chunks/part_* /root/.parts/ 2>/dev/null
if [ ! -d /root/site/numba ]; then
  if [ $(ls /root/.parts/part_* 2>/dev/null | wc -l) -ne 3 ]; then echo "install3: $(ls /root/.parts | tr '\n' ' ') here, 3 parts needed" >&2; return 1; fi
  read W N < .device_lead/chunks_sizes.txt
  cat /root/.parts/part_0 /root/.parts/part_1 /root/.parts/part_2 > /root/all.bin
  mkdir -p /root/site
  head -c $W /root/all.bin | .device_lead/zstd -d -q | tar xf - -C /root/site || return 1
  tail -c $N /root/all.bin | .device_lead/zstd -d -q | tar xf - -C /root/site || return 1
  python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /root/site .device_lead/wheels/*.whl || return 1
  rm -f /root/all.bin
fi
export PYTHONPATH="/root/site:$PWD${PYTHONPATH:+:$PYTHONPATH}"
export PYTHONUNBUFFERED=1
