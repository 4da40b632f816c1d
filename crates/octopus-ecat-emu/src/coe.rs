//! The CoE mailbox server (ETG1000.6 §5.6): SDO expedited, normal and
//! segmented upload/download on top of the drive's object dictionary.

use crate::drive::Drive;
use crate::od::abort;

const MBX_HEADER: usize = 6;
const TYPE_ERR: u8 = 0x00;
const TYPE_COE: u8 = 0x03;
const SERVICE_SDO_REQUEST: u8 = 0x02;
const SERVICE_SDO_RESPONSE: u8 = 0x03;
/// Mailbox error "unsupported protocol" (ETG1000.4 table 30).
const MBX_ERR_UNSUPPORTED_PROTOCOL: u16 = 0x0002;
/// Mailbox error "invalid header / size too short".
const MBX_ERR_SIZE_TOO_SHORT: u16 = 0x0004;

#[derive(Debug, Clone)]
struct Upload {
    data: Vec<u8>,
    at: usize,
    toggle: bool,
}

#[derive(Debug, Clone)]
struct Download {
    index: u16,
    sub: u8,
    data: Vec<u8>,
    size: usize,
    toggle: bool,
}

/// Per-drive CoE state: segmented transfers in progress and the counter.
#[derive(Debug, Clone, Default)]
pub struct CoeServer {
    upload: Option<Upload>,
    download: Option<Download>,
    counter: u8,
}

impl CoeServer {
    /// Handles one mailbox request (`request` is the whole SM0 buffer) and
    /// returns the reply to place in SM1, sized `capacity` bytes.
    pub fn handle(
        &mut self,
        drive: &mut Drive,
        request: &[u8],
        pre_op: bool,
        capacity: usize,
    ) -> Vec<u8> {
        let mut reply = vec![0u8; capacity];
        if request.len() < MBX_HEADER {
            return self.mailbox_error(reply, MBX_ERR_SIZE_TOO_SHORT);
        }
        let len = u16::from_le_bytes([request[0], request[1]]) as usize;
        let kind = request[5] & 0x0F;
        if kind != TYPE_COE {
            return self.mailbox_error(reply, MBX_ERR_UNSUPPORTED_PROTOCOL);
        }
        if len < 2 + 8 || MBX_HEADER + len > request.len() {
            return self.mailbox_error(reply, MBX_ERR_SIZE_TOO_SHORT);
        }
        let body = &request[MBX_HEADER..MBX_HEADER + len];
        let service = body[1] >> 4;
        if service != SERVICE_SDO_REQUEST {
            return self.mailbox_error(reply, MBX_ERR_UNSUPPORTED_PROTOCOL);
        }
        let cmd = body[2];
        let index = u16::from_le_bytes([body[3], body[4]]);
        let sub = body[5];
        let ccs = cmd >> 5;
        let payload = match ccs {
            1 => self.download_initiate(drive, cmd, index, sub, body, pre_op),
            0 => self.download_segment(drive, cmd, body, pre_op),
            2 => self.upload_initiate(drive, cmd, index, sub, capacity),
            3 => self.upload_segment(cmd, capacity),
            4 => {
                self.upload = None;
                self.download = None;
                return Vec::new(); // abort from the master: no reply
            }
            _ => Err((index, sub, abort::COMMAND)),
        };
        let sdo = match payload {
            Ok(p) => p,
            Err((index, sub, code)) => {
                self.upload = None;
                self.download = None;
                let mut p = vec![0x80];
                p.extend(index.to_le_bytes());
                p.push(sub);
                p.extend(code.to_le_bytes());
                p
            }
        };
        self.frame(reply.as_mut_slice(), TYPE_COE, &sdo);
        reply
    }

    fn frame(&mut self, reply: &mut [u8], kind: u8, sdo: &[u8]) {
        self.counter = if self.counter >= 7 {
            1
        } else {
            self.counter + 1
        };
        let len = 2 + sdo.len();
        reply[0..2].copy_from_slice(&(len as u16).to_le_bytes());
        reply[5] = kind | (self.counter << 4);
        // CoE header: number 0, service SDO response.
        reply[6] = 0;
        reply[7] = SERVICE_SDO_RESPONSE << 4;
        reply[8..8 + sdo.len()].copy_from_slice(sdo);
    }

    fn mailbox_error(&mut self, mut reply: Vec<u8>, detail: u16) -> Vec<u8> {
        reply[0..2].copy_from_slice(&4u16.to_le_bytes());
        reply[5] = TYPE_ERR;
        reply[6..8].copy_from_slice(&0x0001u16.to_le_bytes()); // type: mailbox command
        reply[8..10].copy_from_slice(&detail.to_le_bytes());
        reply
    }

    fn download_initiate(
        &mut self,
        drive: &mut Drive,
        cmd: u8,
        index: u16,
        sub: u8,
        body: &[u8],
        pre_op: bool,
    ) -> Result<Vec<u8>, (u16, u8, u32)> {
        if cmd & 0x10 != 0 {
            return Err((index, sub, abort::UNSUPPORTED_ACCESS));
        }
        let expedited = cmd & 0x02 != 0;
        let sized = cmd & 0x01 != 0;
        if expedited {
            let n = if sized {
                4 - ((cmd >> 2) & 0x03) as usize
            } else {
                4
            };
            drive
                .sdo_write(index, sub, &body[6..6 + n], pre_op)
                .map_err(|c| (index, sub, c))?;
        } else {
            let size = u32::from_le_bytes([body[6], body[7], body[8], body[9]]) as usize;
            let here = &body[10..];
            if here.len() >= size {
                drive
                    .sdo_write(index, sub, &here[..size], pre_op)
                    .map_err(|c| (index, sub, c))?;
            } else {
                self.download = Some(Download {
                    index,
                    sub,
                    data: here.to_vec(),
                    size,
                    toggle: false,
                });
            }
        }
        let mut p = vec![0x60];
        p.extend(index.to_le_bytes());
        p.push(sub);
        p.extend([0; 4]);
        Ok(p)
    }

    fn download_segment(
        &mut self,
        drive: &mut Drive,
        cmd: u8,
        body: &[u8],
        pre_op: bool,
    ) -> Result<Vec<u8>, (u16, u8, u32)> {
        let Some(mut d) = self.download.take() else {
            return Err((0, 0, abort::COMMAND));
        };
        let toggle = cmd & 0x10 != 0;
        if toggle != d.toggle {
            return Err((d.index, d.sub, abort::TOGGLE));
        }
        let last = cmd & 0x01 != 0;
        // Segment data follows the command byte; short segments pad to 7.
        let seg = &body[3..];
        let n = if seg.len() <= 7 {
            7 - ((cmd >> 1) & 0x07) as usize
        } else {
            seg.len()
        };
        d.data.extend_from_slice(&seg[..n.min(seg.len())]);
        if last {
            if d.data.len() != d.size {
                return Err((d.index, d.sub, abort::LENGTH));
            }
            drive
                .sdo_write(d.index, d.sub, &d.data, pre_op)
                .map_err(|c| (d.index, d.sub, c))?;
        } else {
            d.toggle = !d.toggle;
            self.download = Some(d);
        }
        Ok(vec![
            0x20 | if toggle { 0x10 } else { 0 },
            0,
            0,
            0,
            0,
            0,
            0,
            0,
        ])
    }

    fn upload_initiate(
        &mut self,
        drive: &Drive,
        cmd: u8,
        index: u16,
        sub: u8,
        capacity: usize,
    ) -> Result<Vec<u8>, (u16, u8, u32)> {
        if cmd & 0x10 != 0 {
            return Err((index, sub, abort::UNSUPPORTED_ACCESS));
        }
        let data = drive.sdo_read(index, sub).map_err(|c| (index, sub, c))?;
        let mut p = Vec::with_capacity(capacity);
        if data.len() <= 4 {
            p.push(0x43 | (((4 - data.len()) as u8) << 2));
            p.extend(index.to_le_bytes());
            p.push(sub);
            let mut d = [0u8; 4];
            d[..data.len()].copy_from_slice(&data);
            p.extend(d);
            return Ok(p);
        }
        // Normal transfer: size, then as much data as the mailbox holds;
        // the rest follows in upload segments.
        let room = capacity - MBX_HEADER - 2 - 8;
        p.push(0x41);
        p.extend(index.to_le_bytes());
        p.push(sub);
        p.extend((data.len() as u32).to_le_bytes());
        let n = data.len().min(room);
        p.extend(&data[..n]);
        if n < data.len() {
            self.upload = Some(Upload {
                data,
                at: n,
                toggle: false,
            });
        }
        Ok(p)
    }

    fn upload_segment(&mut self, cmd: u8, capacity: usize) -> Result<Vec<u8>, (u16, u8, u32)> {
        let Some(mut u) = self.upload.take() else {
            return Err((0, 0, abort::COMMAND));
        };
        let toggle = cmd & 0x10 != 0;
        if toggle != u.toggle {
            return Err((0, 0, abort::TOGGLE));
        }
        let room = capacity - MBX_HEADER - 2 - 1;
        let rest = &u.data[u.at..];
        let n = rest.len().min(room);
        let last = n == rest.len();
        let unused = 7usize.saturating_sub(n) as u8;
        let mut p = vec![(if toggle { 0x10 } else { 0 }) | (unused << 1) | last as u8];
        p.extend(&rest[..n]);
        p.resize(1 + n.max(7), 0);
        u.at += n;
        if !last {
            u.toggle = !u.toggle;
            self.upload = Some(u);
        }
        Ok(p)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::drive::DriveConfig;

    fn drive() -> Drive {
        let mut c =
            DriveConfig::from_description(&octopus_robot::RobotDescription::octopus3().drive);
        c.name = "a device name long enough to need more than one small mailbox".into();
        Drive::new(c)
    }

    fn request(sdo: &[u8]) -> Vec<u8> {
        let mut r = vec![0u8; 128];
        let len = 2 + sdo.len();
        r[0..2].copy_from_slice(&(len as u16).to_le_bytes());
        r[5] = TYPE_COE | 1 << 4;
        r[7] = SERVICE_SDO_REQUEST << 4;
        r[8..8 + sdo.len()].copy_from_slice(sdo);
        r
    }

    #[test]
    fn expedited_upload_and_download() {
        let mut d = drive();
        let mut s = CoeServer::default();
        // Download 0x6060 = 8 (1 byte, expedited, size indicated: n = 3 unused).
        let r = s.handle(
            &mut d,
            &request(&[0x2F, 0x60, 0x60, 0, 8, 0, 0, 0]),
            true,
            128,
        );
        assert_eq!(r[8], 0x60);
        // Upload it back: 0x4F = expedited, 3 bytes unused.
        let r = s.handle(
            &mut d,
            &request(&[0x40, 0x60, 0x60, 0, 0, 0, 0, 0]),
            true,
            128,
        );
        assert_eq!(&r[8..13], &[0x4F, 0x60, 0x60, 0, 8]);
        // Missing object aborts with 0x06020000.
        let r = s.handle(
            &mut d,
            &request(&[0x40, 0x00, 0x20, 0, 0, 0, 0, 0]),
            true,
            128,
        );
        assert_eq!(r[8], 0x80);
        assert_eq!(
            u32::from_le_bytes([r[12], r[13], r[14], r[15]]),
            abort::NO_OBJECT
        );
    }

    #[test]
    fn long_string_uploads_in_segments_that_reassemble() {
        let mut d = drive();
        let name = d.config.name.clone().into_bytes();
        let mut s = CoeServer::default();
        let cap = 32; // a small mailbox forces segmentation
        let r = s.handle(
            &mut d,
            &request(&[0x40, 0x08, 0x10, 0, 0, 0, 0, 0]),
            true,
            cap,
        );
        assert_eq!(r[8], 0x41);
        let size = u32::from_le_bytes([r[12], r[13], r[14], r[15]]) as usize;
        assert_eq!(size, name.len());
        let mut got = r[16..cap].to_vec();
        let mut toggle = 0u8;
        loop {
            let r = s.handle(
                &mut d,
                &request(&[0x60 | toggle, 0, 0, 0, 0, 0, 0, 0]),
                true,
                cap,
            );
            let len = u16::from_le_bytes([r[0], r[1]]) as usize;
            let cmd = r[8];
            assert_eq!(cmd >> 5, 0, "upload segment response");
            assert_eq!(cmd & 0x10, toggle);
            let n = if len - 3 == 7 {
                7 - ((cmd >> 1) & 7) as usize
            } else {
                len - 3
            };
            got.extend(&r[9..9 + n]);
            if cmd & 1 == 1 {
                break;
            }
            toggle ^= 0x10;
        }
        assert_eq!(got, name);
    }

    #[test]
    fn segmented_download_writes_the_whole_value() {
        let mut d = drive();
        let mut s = CoeServer::default();
        // Normal download of 0x607A (4 bytes) split: initiate with 1 byte, then a segment of 3.
        let mut init = vec![0x21, 0x7A, 0x60, 0, 4, 0, 0, 0];
        init.push(0x78);
        let mut req = request(&init);
        // The request length says exactly one data byte follows the size.
        req[0..2].copy_from_slice(&((2 + init.len()) as u16).to_le_bytes());
        let r = s.handle(&mut d, &req, false, 128);
        assert_eq!(r[8], 0x60);
        // Segment: toggle 0, 4 unused of 7, last.
        let seg = [(4 << 1) | 1, 0x56, 0x34, 0x12, 0, 0, 0, 0];
        let r = s.handle(&mut d, &request(&seg), false, 128);
        assert_eq!(r[8], 0x20);
        assert_eq!(d.od.u32(0x607A, 0), 0x1234_5678);
    }

    #[test]
    fn non_coe_mailbox_gets_a_mailbox_error() {
        let mut d = drive();
        let mut s = CoeServer::default();
        let mut r = request(&[0x40, 0, 0x10, 0, 0, 0, 0, 0]);
        r[5] = 0x02 | 1 << 4; // EoE
        let reply = s.handle(&mut d, &r, true, 128);
        assert_eq!(reply[5] & 0x0F, TYPE_ERR);
        assert_eq!(
            u16::from_le_bytes([reply[8], reply[9]]),
            MBX_ERR_UNSUPPORTED_PROTOCOL
        );
    }
}
