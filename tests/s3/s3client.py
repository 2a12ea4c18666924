"""A small S3 client for the tests (stdlib only), signing SigV4 itself, so that what the
daemon stored is read back by code that shares nothing with it. Also starts and stops the
test gateway (rgw_server.sh)."""
import datetime
import hashlib
import hmac
import os
import signal
import subprocess
import tempfile
import urllib.error
import urllib.parse
import urllib.request
import xml.etree.ElementTree as ET

HERE = os.path.dirname(os.path.abspath(__file__))
SCRIPT = os.path.join(HERE, "rgw_server.sh")


class Gateway:
    """A throw-away Ceph RGW (rgw_server.sh) with a user and the bucket S3_BUCKET."""

    def __init__(self):
        self.dir = tempfile.mkdtemp(prefix="kx-rgw-", dir="/tmp")
        out = subprocess.run([SCRIPT, "start", self.dir], check=True, capture_output=True,
                             text=True).stdout
        self.env = dict(l.split("=", 1) for l in out.split() if "=" in l)
        self.endpoint = self.env["S3_ENDPOINT"]
        self.bucket = self.env["S3_BUCKET"]
        self.client = Client(self.endpoint, self.env["S3_ACCESS_KEY"], self.env["S3_SECRET_KEY"],
                             self.env["S3_REGION"])

    def stop_rgw(self):
        subprocess.run([SCRIPT, "stop-rgw", self.dir], check=True)

    def start_rgw(self):
        subprocess.run([SCRIPT, "start-rgw", self.dir], check=True, capture_output=True)

    def _signal_rgw(self, sig):
        with open(os.path.join(self.dir, "run", "client.rgw.pid")) as f:
            os.kill(int(f.read().strip()), sig)

    def pause_rgw(self):
        """SIGSTOP: the gateway hangs (its sockets still accept, nothing answers)."""
        self._signal_rgw(signal.SIGSTOP)

    def resume_rgw(self):
        self._signal_rgw(signal.SIGCONT)

    def stop(self):
        subprocess.run([SCRIPT, "stop", self.dir], check=True)

    def credentials_file(self, path, secret=None):
        with open(path, "w") as f:
            f.write("[default]\naws_access_key_id = %s\naws_secret_access_key = %s\n"
                    % (self.env["S3_ACCESS_KEY"], secret or self.env["S3_SECRET_KEY"]))
        return path


def _q(s, safe="~"):
    return urllib.parse.quote(s, safe=safe)


class Client:
    def __init__(self, endpoint, access, secret, region):
        self.endpoint, self.access, self.secret, self.region = endpoint, access, secret, region
        self.host = urllib.parse.urlparse(endpoint).netloc

    def request(self, method, path, params=(), body=b""):
        """(status, body bytes) of one path-style request; path is /BUCKET[/KEY]."""
        now = datetime.datetime.now(datetime.timezone.utc)
        amz, day = now.strftime("%Y%m%dT%H%M%SZ"), now.strftime("%Y%m%d")
        query = "&".join("%s=%s" % (_q(k), _q(v)) for k, v in sorted(params))
        payload = hashlib.sha256(body).hexdigest()
        headers = {"host": self.host, "x-amz-content-sha256": payload, "x-amz-date": amz}
        names = ";".join(sorted(headers))
        canon = "\n".join([method, _q(path, "/~"), query] +
                          ["%s:%s" % (k, headers[k]) for k in sorted(headers)] +
                          ["", names, payload])
        scope = "%s/%s/s3/aws4_request" % (day, self.region)
        tosign = "\n".join(["AWS4-HMAC-SHA256", amz, scope,
                            hashlib.sha256(canon.encode()).hexdigest()])
        k = ("AWS4" + self.secret).encode()
        for part in (day, self.region, "s3", "aws4_request"):
            k = hmac.new(k, part.encode(), hashlib.sha256).digest()
        sig = hmac.new(k, tosign.encode(), hashlib.sha256).hexdigest()
        headers["Authorization"] = ("AWS4-HMAC-SHA256 Credential=%s/%s, SignedHeaders=%s, "
                                    "Signature=%s" % (self.access, scope, names, sig))
        url = self.endpoint + _q(path, "/~") + ("?" + query if query else "")
        req = urllib.request.Request(url, data=body or None, method=method, headers=headers)
        try:
            with urllib.request.urlopen(req, timeout=60) as r:
                return r.status, r.read()
        except urllib.error.HTTPError as e:
            return e.code, e.read()

    def get(self, bucket, key):
        st, body = self.request("GET", "/%s/%s" % (bucket, key))
        return body if st == 200 else None

    def list_keys(self, bucket, prefix):
        return [k for k, _ in self.list_sizes(bucket, prefix)]

    def list_sizes(self, bucket, prefix):
        """[(key, size)] under prefix."""
        keys, token = [], None
        while True:
            p = [("list-type", "2"), ("prefix", prefix)]
            if token:
                p.append(("continuation-token", token))
            st, body = self.request("GET", "/" + bucket, p)
            assert st == 200, (st, body[:300])
            root = ET.fromstring(body)
            ns = root.tag[:root.tag.index("}") + 1] if root.tag.startswith("{") else ""
            keys += [(c.find(ns + "Key").text, int(c.find(ns + "Size").text))
                     for c in root.findall(ns + "Contents")]
            t = root.find(ns + "NextContinuationToken")
            if root.findtext(ns + "IsTruncated") != "true" or t is None:
                return keys
            token = t.text

    def list_uploads(self, bucket, prefix):
        st, body = self.request("GET", "/" + bucket, [("uploads", ""), ("prefix", prefix)])
        assert st == 200, (st, body[:300])
        root = ET.fromstring(body)
        ns = root.tag[:root.tag.index("}") + 1] if root.tag.startswith("{") else ""
        return [u.findtext(ns + "Key") for u in root.findall(ns + "Upload")]
